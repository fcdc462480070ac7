"""Status, e-stop and the speed limit."""

from __future__ import annotations

import json
import time

from fastapi import APIRouter, Request
from starlette.concurrency import run_in_threadpool

from server import __version__
from server.api.deps import RuntimeDep
from server.api.responses import RUNTIME, errors
from server.api.schemas import Message, SpeedLimit, StatusPublic

router = APIRouter(prefix="/api", tags=["status"], responses=RUNTIME)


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


ESTOP_REASON_MAX = 80
_ESTOP_BODY = {
    "requestBody": {
        "required": False,
        "content": {
            "application/json": {
                "schema": {
                    "description": "any body, none or invalid JSON is accepted; a string "
                    '`reason` is kept (e.g. {"reason": "person on the path"})',
                }
            }
        },
    }
}


@router.post("/estop", response_model=Message, openapi_extra=_ESTOP_BODY)
async def post_estop(request: Request, runtime: RuntimeDep) -> Message:
    """Emergency stop: brakes at once, latches until released, stops any run and drops every
    teleop holder. Always accepted: any body, none, or a broken one; the body is read only
    after the robot is braked, and only a string `reason` is kept (cut to 80 characters)."""
    await run_in_threadpool(runtime.gate.brake)
    try:
        body = await request.body()
    except Exception:  # a client that went away still stopped the robot
        body = b""
    await run_in_threadpool(runtime.estop, estop_reason(body))
    return Message(detail="stopped")


def estop_reason(body: bytes) -> str:
    """The operator's reason from an E-STOP body, whatever it holds ("operator" if none)."""
    try:
        data = json.loads(body) if body else None
    except (ValueError, UnicodeDecodeError):
        return "operator"
    reason = data.get("reason") if isinstance(data, dict) else None
    if not isinstance(reason, str) or not reason.strip():
        return "operator"
    return " ".join(reason.split())[:ESTOP_REASON_MAX]


@router.post("/estop/release", response_model=Message)
def post_estop_release(runtime: RuntimeDep) -> Message:
    """Release a latched E-STOP: the robot stays at rest until someone drives or a run
    starts."""
    runtime.release_estop()
    return Message(detail="released")


@router.put("/speed_limit", response_model=SpeedLimit, responses=errors(400, 422))
def put_speed_limit(body: SpeedLimit, runtime: RuntimeDep) -> SpeedLimit:
    """Cap the robot's speed (autonomous runs and teleop), m/s."""
    runtime.set_speed_limit(body.max_speed_mps)
    return SpeedLimit(max_speed_mps=runtime.status().speed_limit_mps)
