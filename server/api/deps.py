"""Dependencies read from `app.state` (built in the lifespan, never at import time).

REST routes and WebSocket routes use the same ones: `RuntimeDep` (a `HardwareUnavailable`,
503, when the runtime is not running) and `MaybeRuntimeDep` (None then: a WebSocket is
accepted first and closed with a reason).
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, Path, Query, Request
from starlette.requests import HTTPConnection

from server.api.schemas import MAX_ID
from server.config import Settings
from server.services.errors import HardwareUnavailable
from server.services.runtime import Runtime


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def find_runtime(connection: HTTPConnection) -> Runtime | None:
    """The running runtime, or None (before the lifespan built it, or after shutdown)."""
    runtime: Any = getattr(connection.app.state, "runtime", None)
    return runtime  # type: ignore[no-any-return]


def get_runtime(request: Request) -> Runtime:
    runtime = find_runtime(request)
    if runtime is None:
        raise HardwareUnavailable("the runtime is not running")
    return runtime


SettingsDep = Annotated[Settings, Depends(get_settings)]
RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
MaybeRuntimeDep = Annotated[Runtime | None, Depends(find_runtime)]

#: Ids in paths and queries: SQLite's INTEGER range (a larger number is a 422, never a 500).
RouteIdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="a route id")]
RunIdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="a run id")]
RouteIdQuery = Annotated[int | None, Query(ge=1, le=MAX_ID, description="only this route's")]
