"""The network of routes (issue 16): places, junctions, the map and mission plans.

Missions are planned (`POST /api/plans`, a preview) and driven (`POST /api/missions`,
`server.services.missions`).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Response, status

from server.api.deps import RuntimeDep
from server.api.network_schemas import (
    JunctionCreate,
    JunctionPublic,
    MapPublic,
    MissionCreate,
    MissionPlanPublic,
    MissionPlanRequest,
    MissionPublic,
    PlaceCreate,
    PlaceCreated,
    PlacePublic,
    confidence,
)
from server.api.responses import RUNTIME, errors
from server.api.schemas import MAX_ID

router = APIRouter(tags=["network"], responses=RUNTIME)

PlaceIdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="a place id")]
JunctionIdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="a junction id")]
MissionIdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="a mission id")]


@router.post(
    "/api/places",
    response_model=PlaceCreated,
    status_code=status.HTTP_201_CREATED,
    responses=errors(400, 404, 409, 422),
)
def create_place(body: PlaceCreate, runtime: RuntimeDep) -> PlaceCreated:
    """Name a point on a route, or (`"here": true`) where the robot is: its camera image
    localised on every route, the most confident wins (409 with a hint when on none)."""
    network = runtime.network
    if body.here:
        place, here = network.add_place_here(body.name)
        certainty, direction = confidence(here.found.margin), here.found.direction
    else:
        assert body.route_id is not None and body.distance_m is not None
        place = network.add_place(body.name, body.route_id, body.distance_m)
        certainty, direction = None, None
    public = PlacePublic.from_record(place)
    return PlaceCreated(**public.model_dump(), place_id=place.id, confidence=certainty,
                        direction=direction)  # fmt: skip


@router.get("/api/places", response_model=list[PlacePublic])
def read_places(runtime: RuntimeDep) -> list[PlacePublic]:
    return [PlacePublic.from_record(p) for p in runtime.network.places()]


@router.delete(
    "/api/places/{place_id}", status_code=status.HTTP_204_NO_CONTENT, responses=errors(404, 422)
)
def delete_place(place_id: PlaceIdPath, runtime: RuntimeDep) -> Response:
    runtime.network.delete_place(place_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/api/junctions", response_model=list[JunctionPublic])
def read_junctions(runtime: RuntimeDep) -> list[JunctionPublic]:
    """The junctions in use (found after each teach and reference selection)."""
    return [JunctionPublic.from_record(j) for j in runtime.junctions.in_force()]


@router.post(
    "/api/junctions",
    response_model=JunctionPublic,
    status_code=status.HTTP_201_CREATED,
    responses=errors(400, 404, 409, 422),
)
def create_junction(body: JunctionCreate, runtime: RuntimeDep) -> JunctionPublic:
    """Join two routes where the operator knows they meet (complete routes, distances
    within them): the scans keep it, and the map and plans use it at once."""
    junction = runtime.junctions.add(
        body.route_a, body.distance_a_m, body.route_b, body.distance_b_m,
        body.relative_heading_deg, force=body.force,
    )  # fmt: skip
    return JunctionPublic.from_record(junction)


@router.delete(
    "/api/junctions/{junction_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=errors(404, 422),
)
def delete_junction(junction_id: JunctionIdPath, runtime: RuntimeDep) -> Response:
    """Remove a wrong junction: it is not used, and a re-scan does not find it again."""
    runtime.junctions.remove(junction_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/api/map", response_model=MapPublic, response_model_by_alias=True)
def read_map(runtime: RuntimeDep) -> MapPublic:
    """Nodes (places, route starts and ends, junctions) with positions from the taught
    odometry chained through the junctions, and edges (route segments, both ways)."""
    junctions = runtime.junctions
    return MapPublic.from_network(runtime.network.network(), junctions.scanning, junctions.rejected)


@router.post(
    "/api/plans", response_model=MissionPlanPublic, responses=errors(400, 404, 409, 422)
)
def plan_mission(body: MissionPlanRequest, runtime: RuntimeDep) -> MissionPlanPublic:
    """The shortest plan to a place or point (Dijkstra over the map, both directions, a
    turn-around on the spot costs `turn_penalty_m`, default 10 m), not driven (that is
    `POST /api/missions`). 409 when the goal cannot be reached or the robot (without
    `start`) is on no route."""
    start = None if body.start is None else (
        body.start.route_id, body.start.distance_m, body.start.facing
    )  # fmt: skip
    goal = None if body.goal is None else (body.goal.route_id, body.goal.distance_m)
    planned = runtime.network.plan(
        goal_place_id=body.goal_place_id, goal=goal, start=start,
        turn_penalty_m=body.turn_penalty_m,
    )  # fmt: skip
    return MissionPlanPublic.from_planned(planned)


@router.post(
    "/api/missions", response_model=MissionPublic, responses=errors(400, 404, 409, 422)
)
def start_mission(body: MissionCreate, runtime: RuntimeDep) -> MissionPublic:
    """Go to a place or point: the robot localised on every route, the shortest plan, then
    its legs driven one after the other as runs (forward or in reverse, handed over at the
    junctions). 409 when busy, when the robot is on no route or nothing leads there."""
    goal = None if body.goal is None else (body.goal.route_id, body.goal.distance_m)
    started = runtime.missions.start(
        goal_place_id=body.goal_place_id, goal=goal, method=body.method,
        turn_penalty_m=body.turn_penalty_m,
    )  # fmt: skip
    return MissionPublic.from_info(started)


@router.get("/api/missions", response_model=list[MissionPublic], responses=errors(422))
def read_missions(runtime: RuntimeDep) -> list[MissionPublic]:
    """Every mission, newest first."""
    return [MissionPublic.from_info(m) for m in reversed(runtime.missions.list())]


@router.get("/api/missions/{mission_id}", response_model=MissionPublic, responses=errors(404, 422))
def read_mission(mission_id: MissionIdPath, runtime: RuntimeDep) -> MissionPublic:
    return MissionPublic.from_info(runtime.missions.get(mission_id))


@router.post(
    "/api/missions/{mission_id}/stop", response_model=MissionPublic, responses=errors(404, 422)
)
def stop_mission(mission_id: MissionIdPath, runtime: RuntimeDep) -> MissionPublic:
    """Stop a mission (its run stops, no further leg starts); an ended one is unchanged."""
    return MissionPublic.from_info(runtime.missions.stop(mission_id))
