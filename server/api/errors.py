"""Domain errors -> HTTP responses. The only place services errors meet status codes."""

from __future__ import annotations

import math
from typing import Any

from fastapi import FastAPI, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from core.errors import NavigationError
from server.drivers.errors import DriverError
from server.services.errors import (
    Conflict,
    HardwareUnavailable,
    InvalidRequest,
    NotFound,
    ServiceError,
)

STATUS_OF: tuple[tuple[type[Exception], int], ...] = (
    (NotFound, status.HTTP_404_NOT_FOUND),
    (Conflict, status.HTTP_409_CONFLICT),
    (InvalidRequest, status.HTTP_422_UNPROCESSABLE_CONTENT),
    (HardwareUnavailable, status.HTTP_503_SERVICE_UNAVAILABLE),
    (ServiceError, status.HTTP_500_INTERNAL_SERVER_ERROR),
    (NavigationError, status.HTTP_422_UNPROCESSABLE_CONTENT),
    (DriverError, status.HTTP_503_SERVICE_UNAVAILABLE),
)


def http_status_for(error: Exception) -> int:
    """The HTTP status a domain error maps to (500 for anything unknown)."""
    for kind, code in STATUS_OF:
        if isinstance(error, kind):
            return code
    return status.HTTP_500_INTERNAL_SERVER_ERROR


async def _domain_error(request: Request, error: Exception) -> JSONResponse:
    del request
    return JSONResponse(
        {"detail": str(error) or type(error).__name__, "error": type(error).__name__},
        status_code=http_status_for(error),
    )


def _json_safe(value: Any) -> Any:
    """Non-finite floats (a JSON body may hold NaN) as strings, so a 422 never turns 500."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


async def _validation_error(request: Request, error: Exception) -> JSONResponse:
    """FastAPI's 422 body, also when the rejected input was NaN or infinite."""
    del request
    assert isinstance(error, RequestValidationError)
    return JSONResponse(
        {"detail": _json_safe(jsonable_encoder(error.errors()))},
        status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
    )


def install_error_handlers(app: FastAPI) -> None:
    """Register the domain-error handlers (and the NaN-safe 422) on `app`."""
    for kind in (ServiceError, NavigationError, DriverError):
        app.add_exception_handler(kind, _domain_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
