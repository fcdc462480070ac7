"""`GET /api/status`: what the console is doing right now."""

from __future__ import annotations

import time

from fastapi import APIRouter, Request

from server import __version__
from server.api.schemas import StatusPublic

router = APIRouter(prefix="/api", tags=["status"])


@router.get("/status", response_model=StatusPublic)
def read_status(request: Request) -> StatusPublic:
    settings = request.app.state.settings
    return StatusPublic(
        version=__version__,
        hardware=settings.hardware,
        mode="idle",
        uptime_s=time.monotonic() - request.app.state.started_monotonic,
        robot={},
        last_stop_reason=None,
    )
