"""Pydantic models of the network endpoints: places, junctions, the map, mission plans and
what a route's deletion took with it (`server.api.routes.network`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, Field, model_validator

from core.junction_check import Checked
from core.network import Edge, Leg, Network, Node
from server.api.schemas import RecordId, RequestBody
from server.services.missions import MissionInfo
from server.services.network import PlannedMission
from server.store import RouteDeletion
from server.store.network import JunctionRecord, PlaceRecord

Direction = Literal["forward", "reverse"]
Distance = Annotated[float, Field(ge=0.0, le=1e7, allow_inf_nan=False)]
#: Points of a route drawn on the map (the taught path thinned to at most this many).
MAP_POINTS = 200


def confidence(margin: float) -> float:
    """A localisation's margin as the 0..1 confidence the API reports."""
    return min(max(margin, 0.0), 1.0)


def _not_blank(value: str) -> str:
    if not value.strip():
        raise ValueError("name must not be blank")
    return value.strip()


class PlaceCreate(RequestBody):
    """A place `distance_m` along `route_id`, or (`"here": true`) where the robot is."""

    name: Annotated[str, Field(min_length=1, max_length=200), AfterValidator(_not_blank)]
    route_id: RecordId | None = None
    distance_m: Distance | None = None
    here: bool = False

    @model_validator(mode="after")
    def _one_way(self) -> PlaceCreate:
        point = (self.route_id is not None, self.distance_m is not None)
        if point != ((False, False) if self.here else (True, True)):
            raise ValueError('give either "route_id" and "distance_m", or "here": true')
        return self


class PlacePublic(BaseModel):
    id: int
    name: str
    route_id: int
    distance_m: float
    created_unix_s: float

    @classmethod
    def from_record(cls, p: PlaceRecord) -> PlacePublic:
        return cls(id=p.id, name=p.name, route_id=p.route_id, distance_m=p.distance_m,
                   created_unix_s=p.created_unix_s)  # fmt: skip


class PlaceCreated(PlacePublic):
    """The new place; with `"here"`, the localisation's `confidence` (margin, 0..1) and the
    direction the robot faces along the route."""

    place_id: int
    confidence: float | None = None
    direction: Direction | None = None


class JunctionCreate(RequestBody):
    """The operator's junction: (route_a at distance_a_m) is the same place as (route_b at
    distance_b_m); `relative_heading_deg` A's direction of travel there minus B's (deg, CCW
    positive; 0 when B goes on the way A goes, 180 when it comes back the other way).
    Refused (409) where the routes are joined already, and where the map the other junctions
    make puts its two ends too far apart (`core.junction_check`) unless `force` is true."""

    route_a: RecordId
    distance_a_m: Distance
    route_b: RecordId
    distance_b_m: Distance
    relative_heading_deg: Annotated[float, Field(ge=-360.0, le=360.0, allow_inf_nan=False)]
    force: bool = False


class JunctionPublic(BaseModel):
    """(route_a at distance_a_m) is the same place as (route_b at distance_b_m);
    `relative_heading_deg`: A's direction of travel there minus B's (deg, CCW positive);
    `confidence`: the localisation margin (0..1); `source`: found after a teach, by a
    re-scan, or added by the operator."""

    id: int
    route_a: int
    distance_a_m: float
    route_b: int
    distance_b_m: float
    relative_heading_deg: float
    confidence: float
    source: Literal["teach", "scan", "operator"]
    created_unix_s: float

    @classmethod
    def from_record(cls, j: JunctionRecord) -> JunctionPublic:
        return cls(
            id=j.id, route_a=j.route_a, distance_a_m=j.distance_a_m, route_b=j.route_b,
            distance_b_m=j.distance_b_m, relative_heading_deg=j.relative_heading_deg,
            confidence=j.confidence, source=j.source, created_unix_s=j.created_unix_s,
        )  # fmt: skip


class RejectedJunctionPublic(BaseModel):
    """A junction the scan found but left out: on the map the other junctions make, its two
    ends lie `residual_m` apart, more than `allowed_m` (m; `core.junction_check`). If it is
    right after all, remove the junction that misplaces the routes and scan again."""

    route_a: int
    distance_a_m: float
    route_b: int
    distance_b_m: float
    relative_heading_deg: float
    residual_m: float
    allowed_m: float

    @classmethod
    def from_checked(cls, c: Checked) -> RejectedJunctionPublic:
        j = c.junction
        return cls(
            route_a=j.route_a, distance_a_m=j.distance_a_m, route_b=j.route_b,
            distance_b_m=j.distance_b_m, relative_heading_deg=j.relative_heading_deg,
            residual_m=c.residual_m, allowed_m=c.allowed_m,
        )  # fmt: skip


class StopPublic(BaseModel):
    route_id: int
    distance_m: float


class NodePublic(BaseModel):
    """A place (route starts and ends included: `place_id` null) or a junction; `x_m`,
    `y_m` in the frame of its `group`'s first route (its taught odometry); `stops`: where it
    is on each route through it (a junction: two)."""

    id: str
    kind: Literal["place", "junction"]
    name: str
    route_id: int
    distance_m: float
    x_m: float
    y_m: float
    group: int
    place_id: int | None
    junction_id: int | None
    stops: list[StopPublic]

    @classmethod
    def from_node(cls, n: Node) -> NodePublic:
        return cls(
            id=n.id, kind=n.kind, name=n.name, route_id=n.stops[0][0],
            distance_m=n.stops[0][1], x_m=n.x_m, y_m=n.y_m, group=n.group,
            place_id=n.place_id, junction_id=n.junction_id,
            stops=[StopPublic(route_id=r, distance_m=d) for r, d in n.stops],
        )  # fmt: skip


class EdgePublic(BaseModel):
    """The segment of `route_id` from `from_m` to `to_m` between two nodes (both ways)."""

    from_: str = Field(serialization_alias="from", validation_alias="from")
    to: str
    route_id: int
    from_m: float
    to_m: float
    length_m: float

    @classmethod
    def from_edge(cls, e: Edge) -> EdgePublic:
        return cls.model_validate({
            "from": e.from_id, "to": e.to_id, "route_id": e.route_id, "from_m": e.from_m,
            "to_m": e.to_m, "length_m": e.length_m,
        })  # fmt: skip


class MapRoutePublic(BaseModel):
    """A route of the map: its taught path in its group's frame (`path`: [x_m, y_m] points,
    at most 201) and each point's distance along the route (`distances_m`, m, the axis of
    places, plans and a run's `taught_distance_m`: the page places the robot and the plan
    on the path by them)."""

    route_id: int
    name: str
    length_m: float
    group: int
    path: list[tuple[float, float]]
    distances_m: list[float]


class MapPublic(BaseModel):
    """`GET /api/map`: nodes, edges, the routes drawn, whether a junction scan is still
    running (the map changes when it ends), and the junctions the scans left out because
    the map could not hold them (`rejected_junctions`)."""

    nodes: list[NodePublic]
    edges: list[EdgePublic]
    routes: list[MapRoutePublic]
    scanning: bool
    rejected_junctions: list[RejectedJunctionPublic] = []

    @classmethod
    def from_network(
        cls, net: Network, scanning: bool, rejected: Sequence[Checked] = ()
    ) -> MapPublic:
        routes = []
        for route_id, shape in net.routes.items():
            path = net.world_path(route_id)
            step = max(1, -(-path.shape[0] // MAP_POINTS))
            rows = [*range(0, path.shape[0], step), path.shape[0] - 1] if path.shape[0] else []
            routes.append(MapRoutePublic(
                route_id=route_id, name=shape.name, length_m=shape.length_m,
                group=net.groups[route_id],
                path=[(float(path[i, 0]), float(path[i, 1])) for i in rows],
                distances_m=[float(shape.distances_m[i]) for i in rows],
            ))  # fmt: skip
        return cls(
            nodes=[NodePublic.from_node(n) for n in net.nodes],
            edges=[EdgePublic.from_edge(e) for e in net.edges],
            routes=routes,
            scanning=scanning,
            rejected_junctions=[RejectedJunctionPublic.from_checked(c) for c in rejected],
        )


class GoalRequest(RequestBody):
    route_id: RecordId
    distance_m: Distance


class StartRequest(GoalRequest):
    """Where the mission starts; `facing` the way the robot faces along the route (null:
    either way is free)."""

    facing: Direction | None = None


class MissionPlanRequest(RequestBody):
    """Plan to a place (`goal_place_id`) or a point (`goal`); from `start` or, without it,
    from where the robot is found (its camera image localised on every route)."""

    goal_place_id: RecordId | None = None
    goal: GoalRequest | None = None
    start: StartRequest | None = None
    turn_penalty_m: float | None = Field(None, ge=0.0, le=1e6, allow_inf_nan=False)

    @model_validator(mode="after")
    def _one_goal(self) -> MissionPlanRequest:
        if (self.goal_place_id is None) == (self.goal is None):
            raise ValueError('give either "goal_place_id" or "goal"')
        return self


class LegPublic(BaseModel):
    """Follow `route_id` from `from_m` to `to_m` ("reverse": back along it, facing the way
    of travel); `turn_deg` on the spot first (CCW positive)."""

    route_id: int
    from_m: float
    to_m: float
    direction: Direction
    turn_deg: float
    length_m: float

    @classmethod
    def from_leg(cls, g: Leg) -> LegPublic:
        return cls(route_id=g.route_id, from_m=g.from_m, to_m=g.to_m, direction=g.direction,
                   turn_deg=g.turn_deg, length_m=g.length_m)  # fmt: skip


class MissionPlanPublic(BaseModel):
    """A plan only (`state` "planned", `executed` false): `POST /api/missions` plans the
    same way and drives it."""

    state: Literal["planned"] = "planned"
    executed: bool = False
    plan: list[LegPublic]
    length_m: float
    cost_m: float
    turnarounds: int
    via: list[str]
    start: StartRequest
    goal: GoalRequest
    goal_place_id: int | None
    start_confidence: float | None
    notice: str

    @classmethod
    def from_planned(cls, p: PlannedMission) -> MissionPlanPublic:
        route_id, distance, facing = p.start
        return cls(
            plan=[LegPublic.from_leg(g) for g in p.plan.legs],
            length_m=p.plan.length_m, cost_m=p.plan.cost_m, turnarounds=p.plan.turnarounds,
            via=list(p.plan.via),
            start=StartRequest(route_id=route_id, distance_m=max(distance, 0.0), facing=facing),
            goal=GoalRequest(route_id=p.goal[0], distance_m=max(p.goal[1], 0.0)),
            goal_place_id=p.goal_place_id,
            start_confidence=None if p.located is None else confidence(p.located.found.margin),
            notice="a plan only: POST /api/missions plans and drives it",
        )  # fmt: skip


class PlaceGone(BaseModel):
    id: int
    name: str


class RouteDeleted(BaseModel):
    """What went with a deleted route: its places, its junctions and the missions over it."""

    route_id: int
    places: list[PlaceGone]
    junctions: list[int]
    missions: list[int]

    @classmethod
    def from_deletion(cls, d: RouteDeletion) -> RouteDeleted:
        return cls(
            route_id=d.route_id,
            places=[PlaceGone(id=i, name=n) for i, n in d.places],
            junctions=list(d.junctions),
            missions=list(d.missions),
        )


class MissionCreate(RequestBody):
    """Go to a place (`goal_place_id`) or a point (`goal`) from where the robot is."""

    goal_place_id: RecordId | None = None
    goal: GoalRequest | None = None
    method: Literal["zk", "matsumoto"] = "zk"
    turn_penalty_m: float | None = Field(None, ge=0.0, le=1e6, allow_inf_nan=False)

    @model_validator(mode="after")
    def _one_goal(self) -> MissionCreate:
        if (self.goal_place_id is None) == (self.goal is None):
            raise ValueError('give either "goal_place_id" or "goal"')
        return self


class MissionLegPublic(BaseModel):
    """A leg of a mission: `route_id` from `from_m` to `to_m` (m), its run once started."""

    route_id: int
    from_m: float
    to_m: float
    direction: Direction
    run_id: int | None
    state: str


class MissionPublic(BaseModel):
    """A mission: `state` running, completed or stopped; `leg` the leg being driven
    (0-based); `metrics.goal_error_m` on the simulator once ended."""

    id: int
    mission_id: int
    state: str
    method: str
    goal_place_id: int | None
    goal: GoalRequest
    plan: list[MissionLegPublic]
    leg: int
    progress: float
    stop_reason: str | None
    metrics: dict[str, Any]

    @classmethod
    def from_info(cls, m: MissionInfo) -> MissionPublic:
        return cls(
            id=m.id, mission_id=m.id, state=m.state, method=m.method,
            goal_place_id=m.goal_place_id,
            goal=GoalRequest(route_id=m.goal_route_id, distance_m=max(m.goal_distance_m, 0.0)),
            plan=[
                MissionLegPublic(route_id=g.route_id, from_m=g.from_m, to_m=g.to_m,
                                 direction=g.direction, run_id=g.run_id, state=g.state)
                for g in m.plan
            ],
            leg=m.leg, progress=min(max(m.progress, 0.0), 1.0), stop_reason=m.stop_reason,
            metrics=m.metrics,
        )  # fmt: skip
