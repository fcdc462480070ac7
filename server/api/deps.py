"""Dependencies read from `app.state` (built in the lifespan, never at import time)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, Request

from server.config import Settings
from server.services.errors import HardwareUnavailable
from server.services.runtime import Runtime


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_runtime(request: Request) -> Runtime:
    runtime: Any = getattr(request.app.state, "runtime", None)
    if runtime is None:
        raise HardwareUnavailable("the runtime is not running")
    return runtime  # type: ignore[no-any-return]


SettingsDep = Annotated[Settings, Depends(get_settings)]
RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
