"""Domain errors -> HTTP responses. The only place services errors meet status codes."""

from __future__ import annotations

from fastapi import FastAPI, Request, status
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


def install_error_handlers(app: FastAPI) -> None:
    """Register the domain-error handlers on `app`."""
    for kind in (ServiceError, NavigationError, DriverError):
        app.add_exception_handler(kind, _domain_error)
