"""Domain errors -> HTTP responses. The only place services errors meet status codes."""

from __future__ import annotations

import json
from typing import Any

from fastapi import FastAPI, Request, status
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
    body = {"detail": str(error) or type(error).__name__, "error": type(error).__name__}
    hint = getattr(error, "hint", None)
    if isinstance(hint, str):
        body["hint"] = hint
    return JSONResponse(body, status_code=http_status_for(error))


async def _validation_error(request: Request, error: Exception) -> JSONResponse:
    """422 for a malformed request, naming each bad field; an input that JSON cannot carry
    (NaN, Infinity, bytes) is shown as text rather than failing the answer with a 500."""
    del request
    assert isinstance(error, RequestValidationError)
    details = [
        {
            "loc": list(e.get("loc", ())),
            "msg": e.get("msg", ""),
            "type": e.get("type", ""),
            **({"input": _plain(e["input"])} if "input" in e else {}),
        }
        for e in error.errors()
    ]
    return JSONResponse({"detail": details}, status_code=status.HTTP_422_UNPROCESSABLE_CONTENT)


def _plain(value: Any) -> Any:
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
        return repr(value)[:200]
    return value


def install_error_handlers(app: FastAPI) -> None:
    """Register the domain-error and validation-error handlers on `app`."""
    for kind in (ServiceError, NavigationError, DriverError):
        app.add_exception_handler(kind, _domain_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
