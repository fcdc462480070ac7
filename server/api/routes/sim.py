"""Simulator only: place the robot, read its ground truth."""

from __future__ import annotations

import math

from fastapi import APIRouter

from server.api.deps import RuntimeDep
from server.api.responses import RUNTIME, errors
from server.api.schemas import Message, SimReset, SimToRouteStart, SimTruth

router = APIRouter(prefix="/api/sim", tags=["simulator"], responses=RUNTIME)


@router.post("/reset", response_model=Message, responses=errors(400, 409, 422))
def reset_sim(body: SimReset, runtime: RuntimeDep) -> Message:
    """Place the simulated robot (world frame) and set the lighting condition."""
    runtime.sim_reset(body.x_m, body.y_m, body.theta_deg, body.condition)
    return Message(detail="reset")


@router.post("/to_route_start", response_model=SimTruth, responses=errors(400, 404, 409, 422))
def to_route_start(body: SimToRouteStart, runtime: RuntimeDep) -> SimTruth:
    """Put the simulated robot where teaching of the route began (503 on real hardware)."""
    pose = runtime.sim_to_route_start(body.route_id)
    return SimTruth(x_m=pose.x_m, y_m=pose.y_m, theta_deg=math.degrees(pose.theta_rad))


@router.get("/truth", response_model=SimTruth)
def read_truth(runtime: RuntimeDep) -> SimTruth:
    """Ground-truth pose of the simulated robot (503 on real hardware)."""
    pose = runtime.sim_truth()
    return SimTruth(x_m=pose.x_m, y_m=pose.y_m, theta_deg=math.degrees(pose.theta_rad))
