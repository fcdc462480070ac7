"""Status, e-stop and the speed limit."""

from __future__ import annotations

import time

from fastapi import APIRouter, Request

from server import __version__
from server.api.deps import RuntimeDep
from server.api.schemas import EstopRequest, Message, SpeedLimit, StatusPublic

router = APIRouter(prefix="/api", tags=["status"])


@router.get("/status", response_model=StatusPublic)
def read_status(request: Request, runtime: RuntimeDep) -> StatusPublic:
    """What the console is doing now: mode, robot, link, camera rate, last stop reason."""
    state = request.app.state
    view = getattr(state, "live_view", None)
    return StatusPublic.from_runtime(
        runtime.status(),
        version=__version__,
        uptime_s=time.monotonic() - state.started_monotonic,
        viser_path="/viser/" if view is not None and view.server is not None else None,
        token_required=state.access_token is not None,
    )


@router.post("/estop", response_model=Message)
def post_estop(runtime: RuntimeDep, body: EstopRequest | None = None) -> Message:
    """Emergency stop: the robot halts and any active run stops. Always accepted."""
    reason = body.reason if body is not None else "operator"
    runtime.estop(reason)
    return Message(detail="stopped")


@router.put("/speed_limit", response_model=SpeedLimit)
def put_speed_limit(body: SpeedLimit, runtime: RuntimeDep) -> SpeedLimit:
    """Cap the robot's speed (autonomous runs and teleop), m/s."""
    runtime.set_speed_limit(body.max_speed_mps)
    return SpeedLimit(max_speed_mps=runtime.status().speed_limit_mps)
