"""Autonomous runs: start, watch, stop, history."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import RouteIdQuery, RunIdPath, RuntimeDep
from server.api.responses import RUNTIME, errors
from server.api.schemas import RunCreate, RunPublic, RunStarted

router = APIRouter(prefix="/api/runs", tags=["runs"], responses=RUNTIME)


@router.post("", response_model=RunStarted, responses=errors(400, 404, 409, 422))
def start_run(body: RunCreate, runtime: RuntimeDep) -> RunStarted:
    """Repeat a taught route from where the robot stands on it, forward or in reverse
    (turning on the spot first when it faces the other way); 409 with a hint when it is not
    on the route, or busy."""
    experiences = body.experiences if isinstance(body.experiences, bool) else list(body.experiences)
    started = runtime.start_run(
        body.route_id, body.method, body.direction, body.to_m, experiences=experiences
    )
    return RunStarted(
        run_id=started.run_id,
        references_selected=started.references_selected,
        notice=started.notice,
        start_distance_m=started.start_distance_m,
        start_heading_deg=started.start_heading_deg,
        direction=started.direction,  # type: ignore[arg-type]
        turn_deg=started.turn_deg,
    )


@router.get("", response_model=list[RunPublic], responses=errors(422))
def read_runs(runtime: RuntimeDep, route_id: RouteIdQuery = None) -> list[RunPublic]:
    """Run history (optionally of one route), newest first, with metrics."""
    runs = [RunPublic.from_info(r) for r in runtime.list_runs(route_id)]
    return sorted(runs, key=lambda r: r.started_unix_s, reverse=True)


@router.get("/{run_id}", response_model=RunPublic, responses=errors(404, 422))
def read_run(run_id: RunIdPath, runtime: RuntimeDep) -> RunPublic:
    return RunPublic.from_info(runtime.get_run(run_id))


@router.post("/{run_id}/stop", response_model=RunPublic, responses=errors(404, 422))
def stop_run(run_id: RunIdPath, runtime: RuntimeDep) -> RunPublic:
    return RunPublic.from_info(runtime.stop_run(run_id))
