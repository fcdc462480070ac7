"""A network of taught routes: places, junctions, a map and shortest plans (not in the paper).

The paper's future work: "merge routes and create a topological map that would allow the
robot to travel from any starting point to any end point". Here:

- **Nodes** are places (named points on a route; every route's start and end are places)
  and junctions (route A at distance a is the same place as route B at distance b).
- **Edges** are the route segments between consecutive nodes on a route, traversable both
  ways ("forward" along the taught direction, "reverse" back along it), their length the
  difference of the along-route distances (m).
- **Positions** (for display): the taught odometry of each route chained through the
  junctions: a breadth-first search from the first route (lowest id) of each connected
  group; each route's frame is placed in its parent's by the rigid 2-D transform that
  maps the route's pose at its junctions onto the parent's (rotation: the circular mean
  over those junctions, translation: the mean). Routes not joined to the first one form
  their own groups (`Node.group`), each in its own frame.
- **Plans**: Dijkstra over states (node, route, direction) with the edge lengths as costs
  and `turn_penalty_m` for every turn-around on the spot (the direction of travel changes
  by more than 90 deg at a node: a reversal on the same route, or a junction whose
  relative heading says so). The plan is a list of legs, each one route followed forward or
  in reverse between two distances, with the on-the-spot turn before it.

Headings: `Junction.relative_heading_deg` is route A's direction of travel at a minus route
B's at b (deg, CCW positive). Distances are the navigator's along-route axis (m, 0 at the
first reference).
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from core.global_localisation import wrap_deg

Direction = Literal["forward", "reverse"]
NodeKind = Literal["place", "junction"]
F64 = NDArray[np.float64]

#: The default cost (m) of turning around on the spot in a plan.
TURN_PENALTY_M = 10.0
#: A change of travel direction by more than this (deg) is a turn-around.
TURN_AROUND_DEG = 90.0


class NoPath(ValueError):
    """No route of the network leads from the start to the goal."""


@dataclass(frozen=True, slots=True, eq=False)
class RouteShape:
    """A route's taught odometry: `distances_m` (M,) non-decreasing from 0 (m), `poses`
    (M, 3) x_m, y_m, theta_rad in the route's own odometry frame."""

    route_id: int
    name: str
    distances_m: F64
    poses: F64

    def __post_init__(self) -> None:
        d, p = np.asarray(self.distances_m), np.asarray(self.poses)
        if d.ndim != 1 or d.shape[0] < 1 or p.shape != (d.shape[0], 3):
            raise ValueError(f"distances_m (M,) and poses (M, 3), got {d.shape}, {p.shape}")
        if not (np.all(np.isfinite(d)) and np.all(np.isfinite(p))):
            raise ValueError("distances_m and poses must be finite")
        if np.any(np.diff(d) < 0):
            raise ValueError("distances_m must be non-decreasing")

    @property
    def length_m(self) -> float:
        return float(self.distances_m[-1])

    def pose_at(self, distance_m: float) -> tuple[float, float, float]:
        """Interpolated (x_m, y_m, theta_rad) at `distance_m` (clamped to the route)."""
        d = self.distances_m
        theta = np.unwrap(self.poses[:, 2])
        return (
            float(np.interp(distance_m, d, self.poses[:, 0])),
            float(np.interp(distance_m, d, self.poses[:, 1])),
            float(np.interp(distance_m, d, theta)),
        )


@dataclass(frozen=True, slots=True)
class Place:
    """A named point `distance_m` (m) along route `route_id`."""

    id: int
    name: str
    route_id: int
    distance_m: float


@dataclass(frozen=True, slots=True)
class Junction:
    """(route_a at distance_a_m) is the same place as (route_b at distance_b_m); see the
    module docstring for `relative_heading_deg`."""

    id: int
    route_a: int
    distance_a_m: float
    route_b: int
    distance_b_m: float
    relative_heading_deg: float


@dataclass(frozen=True, slots=True)
class Node:
    """A node of the map: where it is on each route through it (`stops`: (route_id,
    distance_m) pairs), its position (m, in the frame of its `group`'s first route)."""

    id: str
    kind: NodeKind
    name: str
    stops: tuple[tuple[int, float], ...]
    x_m: float
    y_m: float
    group: int
    place_id: int | None = None
    junction_id: int | None = None


@dataclass(frozen=True, slots=True)
class Edge:
    """The segment of route `route_id` from `from_m` to `to_m` (m, from_m <= to_m)
    between nodes `from_id` and `to_id`."""

    from_id: str
    to_id: str
    route_id: int
    from_m: float
    to_m: float

    @property
    def length_m(self) -> float:
        return self.to_m - self.from_m


@dataclass(frozen=True, slots=True)
class Transform2D:
    """A rigid 2-D transform: rotate by `phi_rad`, then translate by (tx_m, ty_m)."""

    phi_rad: float = 0.0
    tx_m: float = 0.0
    ty_m: float = 0.0

    def apply(self, x_m: float, y_m: float) -> tuple[float, float]:
        c, s = math.cos(self.phi_rad), math.sin(self.phi_rad)
        return c * x_m - s * y_m + self.tx_m, s * x_m + c * y_m + self.ty_m

    def then(self, outer: Transform2D) -> Transform2D:
        """`outer` after this one."""
        tx, ty = outer.apply(self.tx_m, self.ty_m)
        return Transform2D(self.phi_rad + outer.phi_rad, tx, ty)


@dataclass(frozen=True, slots=True, eq=False)
class Network:
    """The map: routes, nodes, edges and each route's frame (`frames[route_id]`: its
    transform into its group's frame, `groups[route_id]`: the group)."""

    routes: Mapping[int, RouteShape]
    places: tuple[Place, ...]
    junctions: tuple[Junction, ...]
    nodes: tuple[Node, ...]
    edges: tuple[Edge, ...]
    frames: Mapping[int, Transform2D]
    groups: Mapping[int, int]

    def world_path(self, route_id: int) -> F64:
        """(M, 2) the route's taught positions in its group's frame (m)."""
        shape, frame = self.routes[route_id], self.frames[route_id]
        pts = [frame.apply(float(x), float(y)) for x, y in shape.poses[:, :2]]
        return np.asarray(pts, dtype=np.float64).reshape(-1, 2)

    def point_at(self, route_id: int, distance_m: float) -> tuple[float, float]:
        """(x_m, y_m) in the group's frame of the point `distance_m` (m, clamped) along
        route `route_id`: where the robot is when a run there says that distance."""
        x, y, _ = self.routes[route_id].pose_at(distance_m)
        return self.frames[route_id].apply(x, y)

    def leg_path(self, route_id: int, from_m: float, to_m: float) -> F64:
        """(K, 2) the stretch of route `route_id` from `from_m` to `to_m` (m) in the group's
        frame, in the order of travel (see `path_between`)."""
        return path_between(
            self.routes[route_id].distances_m, self.world_path(route_id), from_m, to_m
        )


@dataclass(frozen=True, slots=True)
class Leg:
    """Follow route `route_id` from `from_m` to `to_m` (m): "forward" when to_m >= from_m,
    else "reverse". `turn_deg`: the on-the-spot turn before it (deg, CCW positive; 0 when
    the start's facing is not known)."""

    route_id: int
    from_m: float
    to_m: float
    direction: Direction
    turn_deg: float = 0.0

    @property
    def length_m(self) -> float:
        return abs(self.to_m - self.from_m)


@dataclass(frozen=True, slots=True)
class Plan:
    """A shortest plan: `legs`, their total `length_m`, the `turnarounds` on the spot and
    `cost_m` = length + turnarounds x the penalty; `via` the node ids passed."""

    legs: tuple[Leg, ...]
    length_m: float
    cost_m: float
    turnarounds: int
    via: tuple[str, ...] = field(default=())


# ----------------------------------------------------------------------------- the map
def path_between(distances_m: F64, xy: F64, from_m: float, to_m: float) -> F64:
    """(K, 2) the polyline `xy` (M, 2), sampled at `distances_m` (M,) non-decreasing (m),
    from `from_m` to `to_m` (m, each clamped to the route): both ends interpolated, the
    samples strictly between them kept, in the order of travel (reversed when `to_m` <
    `from_m`). K >= 2 when M >= 1 (both ends equal for a zero-length stretch)."""
    d = np.asarray(distances_m, dtype=np.float64)
    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    lo, hi = sorted(min(max(float(v), float(d[0])), float(d[-1])) for v in (from_m, to_m))

    def at(v: float) -> F64:
        return np.array([np.interp(v, d, pts[:, 0]), np.interp(v, d, pts[:, 1])])

    inside = pts[(d > lo) & (d < hi)]
    out = np.vstack([at(lo), inside, at(hi)])
    return out if to_m >= from_m else out[::-1].copy()


def build_network(
    routes: Iterable[RouteShape], places: Iterable[Place], junctions: Iterable[Junction]
) -> Network:
    """The map of `routes` with `places` and `junctions` (those naming a route not in
    `routes` are left out; distances are clamped to the route)."""
    shapes = {r.route_id: r for r in sorted(routes, key=lambda r: r.route_id)}
    kept_places = tuple(p for p in places if p.route_id in shapes)
    kept_junctions = tuple(
        j for j in junctions
        if j.route_a in shapes and j.route_b in shapes and j.route_a != j.route_b
    )  # fmt: skip
    frames, groups = route_frames(shapes, kept_junctions)

    def at(route_id: int, d: float) -> tuple[float, float]:
        x, y, _ = shapes[route_id].pose_at(d)
        return frames[route_id].apply(x, y)

    def clamp(route_id: int, d: float) -> float:
        return min(max(float(d), 0.0), shapes[route_id].length_m)

    nodes: list[Node] = []
    for r in shapes.values():
        for suffix, d in (("start", 0.0), ("end", r.length_m)):
            x, y = at(r.route_id, d)
            nodes.append(Node(f"route:{r.route_id}:{suffix}", "place", f"{r.name} {suffix}",
                              ((r.route_id, d),), x, y, groups[r.route_id]))  # fmt: skip
    for p in kept_places:
        d = clamp(p.route_id, p.distance_m)
        x, y = at(p.route_id, d)
        nodes.append(Node(f"place:{p.id}", "place", p.name, ((p.route_id, d),), x, y,
                          groups[p.route_id], place_id=p.id))  # fmt: skip
    for j in kept_junctions:
        da, db = clamp(j.route_a, j.distance_a_m), clamp(j.route_b, j.distance_b_m)
        (xa, ya), (xb, yb) = at(j.route_a, da), at(j.route_b, db)
        nodes.append(Node(f"junction:{j.id}", "junction", f"junction {j.id}",
                          ((j.route_a, da), (j.route_b, db)), 0.5 * (xa + xb), 0.5 * (ya + yb),
                          groups[j.route_a], junction_id=j.id))  # fmt: skip
    edges = tuple(
        Edge(a_id, b_id, route_id, a_d, b_d)
        for route_id, stops in _stops_by_route(nodes).items()
        for (a_d, a_id), (b_d, b_id) in itertools.pairwise(stops)
    )
    return Network(shapes, kept_places, kept_junctions, tuple(nodes), edges, frames, groups)


def route_frames(
    routes: Mapping[int, RouteShape], junctions: Sequence[Junction]
) -> tuple[dict[int, Transform2D], dict[int, int]]:
    """Each route's transform into its group's frame and its group (the lowest route id in
    it), by breadth-first search over the junctions (see the module docstring)."""
    links: dict[int, list[Junction]] = {r: [] for r in routes}
    for j in junctions:
        links[j.route_a].append(j)
        links[j.route_b].append(j)
    frames: dict[int, Transform2D] = {}
    groups: dict[int, int] = {}
    for root in sorted(routes):
        if root in frames:
            continue
        frames[root], groups[root] = Transform2D(), root
        queue = deque([root])
        while queue:
            parent = queue.popleft()
            children = sorted({j.route_b if j.route_a == parent else j.route_a
                               for j in links[parent]} - frames.keys())  # fmt: skip
            for child in children:
                shared = [j for j in links[parent] if child in (j.route_a, j.route_b)]
                local = child_in_parent(routes[child], routes[parent], shared)
                frames[child], groups[child] = local.then(frames[parent]), root
                queue.append(child)
    return frames, groups


def child_in_parent(
    child: RouteShape, parent: RouteShape, shared: Sequence[Junction]
) -> Transform2D:
    """The rigid transform of `child`'s odometry frame into `parent`'s from the junctions
    between them (rotation: circular mean; translation: mean)."""
    pairs = []
    for j in shared:
        if j.route_a == child.route_id:  # heading of child's travel = parent's + relative
            dc, dp, rel = j.distance_a_m, j.distance_b_m, math.radians(j.relative_heading_deg)
        else:
            dc, dp, rel = j.distance_b_m, j.distance_a_m, -math.radians(j.relative_heading_deg)
        pc, pp = child.pose_at(dc), parent.pose_at(dp)
        pairs.append((pc, pp, pp[2] + rel - pc[2]))
    phi = math.atan2(sum(math.sin(p[2]) for p in pairs), sum(math.cos(p[2]) for p in pairs))
    rotate = Transform2D(phi)
    moved = [rotate.apply(pc[0], pc[1]) for pc, _, _ in pairs]
    tx = sum(pp[0] - m[0] for (_, pp, _), m in zip(pairs, moved, strict=True)) / len(pairs)
    ty = sum(pp[1] - m[1] for (_, pp, _), m in zip(pairs, moved, strict=True)) / len(pairs)
    return Transform2D(phi, tx, ty)


def _stops_by_route(nodes: Iterable[Node]) -> dict[int, list[tuple[float, str]]]:
    """Per route, its nodes' (distance_m, node id) sorted along it."""
    out: dict[int, list[tuple[float, str]]] = {}
    for n in nodes:
        for route_id, d in n.stops:
            out.setdefault(route_id, []).append((d, n.id))
    for stops in out.values():  # at one distance: a route's start first, its end last
        stops.sort(key=lambda s: (s[0], s[1].endswith(":end") - s[1].endswith(":start"), s[1]))
    return out


# ----------------------------------------------------------------------------- plans
_START, _GOAL = "@start", "@goal"
#: node id, route id, +1 forward / -1 reverse, the heading it arrived at the node with (deg)
_State = tuple[str, int, int, float]


def plan_path(
    network: Network,
    start: tuple[int, float],
    goal: tuple[int, float],
    *,
    facing: Direction | None = None,
    turn_penalty_m: float = TURN_PENALTY_M,
) -> Plan:
    """The cheapest plan from `start` to `goal`, each (route_id, distance_m).

    `facing`: the way the robot faces along the start's route (None: unknown, either way
    is free). Turns are measured between the direction the robot arrived at a node with
    and the one it leaves with (headings of the taught routes in their group's frame), so
    two quarter turns at one place are one turn-around. `NoPath` when the goal cannot be
    reached; `ValueError` for an unknown route or a negative penalty.
    """
    if not (math.isfinite(turn_penalty_m) and turn_penalty_m >= 0):
        raise ValueError(f"turn_penalty_m must be finite and >= 0, got {turn_penalty_m!r}")
    for route_id, _ in (start, goal):
        if route_id not in network.routes:
            raise ValueError(f"route {route_id} is not in the network")
    s_route, g_route = start[0], goal[0]
    s_d = min(max(float(start[1]), 0.0), network.routes[s_route].length_m)
    g_d = min(max(float(goal[1]), 0.0), network.routes[g_route].length_m)
    ends = (
        Node(_START, "place", "start", ((s_route, s_d),), 0.0, 0.0, 0),
        Node(_GOAL, "place", "goal", ((g_route, g_d),), 0.0, 0.0, 0),
    )
    nodes = {n.id: n for n in (*network.nodes, *ends)}
    stops = _stops_by_route(nodes.values())
    index = {(r, nid): i for r, lst in stops.items() for i, (_, nid) in enumerate(lst)}

    def heading(route_id: int, sign: int, d: float) -> float:
        """Direction of travel (deg, in the route's group frame)."""
        theta = network.routes[route_id].pose_at(d)[2] + network.frames[route_id].phi_rad
        return round(wrap_deg(math.degrees(theta) + (0.0 if sign > 0 else 180.0)), 6)

    first = [1, -1] if facing is None else [1 if facing == "forward" else -1]
    best: dict[_State, float] = {}
    back: dict[_State, _State | None] = {}
    tie = itertools.count()
    heap: list[tuple[float, int, _State, _State | None]] = []
    for sign in first:  # a robot facing the other way turns around at the start first
        heapq.heappush(
            heap, (0.0, next(tie), (_START, s_route, sign, heading(s_route, sign, s_d)), None)
        )
    reached: _State | None = None
    while heap:
        cost, _, state, prev = heapq.heappop(heap)
        if state in best:
            continue
        best[state], back[state] = cost, prev
        node_id, route_id, sign, arrived = state
        if node_id == _GOAL:
            reached = state
            break
        i = index[(route_id, node_id)]
        lst = stops[route_id]
        # the next stop that way, and any stop at this very distance (either side of it)
        ahead = [k for k in (i - 1, i + 1) if 0 <= k < len(lst) and lst[k][0] == lst[i][0]]
        if 0 <= i + sign < len(lst):
            ahead.append(i + sign)
        for k in ahead:
            step = abs(lst[k][0] - lst[i][0])
            came = heading(route_id, sign, lst[k][0]) if step > 0 else arrived
            heapq.heappush(heap, (cost + step, next(tie), (lst[k][1], route_id, sign, came), state))
        for other_route, d in nodes[node_id].stops:
            for other_sign in (1, -1):
                nxt = (node_id, other_route, other_sign, arrived)
                if (other_route, other_sign) == (route_id, sign) or nxt in best:
                    continue
                around = abs(wrap_deg(heading(other_route, other_sign, d) - arrived))
                extra = turn_penalty_m if around > TURN_AROUND_DEG else 0.0
                heapq.heappush(heap, (cost + extra, next(tie), nxt, state))
    if reached is None:
        raise NoPath(
            f"no way from route {s_route} at {s_d:.1f} m to route {g_route} at {g_d:.1f} m: "
            "the routes are not joined by junctions"
        )
    path: list[_State] = []
    at: _State | None = reached
    while at is not None:
        path.append(at)
        at = back[at]
    path.reverse()
    return _plan(path, stops, index, heading, best[reached], facing is not None)


def _plan(
    path: Sequence[_State],
    stops: Mapping[int, Sequence[tuple[float, str]]],
    index: Mapping[tuple[int, str], int],
    heading: Callable[[int, int, float], float],
    cost_m: float,
    known_facing: bool,
) -> Plan:
    """The legs of a path of states: travel on one route in one direction is one leg; its
    `turn_deg` is from the heading the robot arrived with to the one the leg sets off with."""
    legs: list[Leg] = []
    turnarounds = 0
    last_heading = path[0][3] if known_facing else None

    def at(state: _State) -> float:
        return stops[state[1]][index[(state[1], state[0])]][0]

    for prev, state in itertools.pairwise(path):
        _, route_id, sign, _ = state
        d0, d1 = at(prev), at(state)
        if prev[0] == state[0] or d0 == d1:  # a turn on the spot, or nothing to drive
            continue
        last = legs[-1] if legs else None
        out = heading(route_id, sign, d0)
        turn = 0.0 if last_heading is None else wrap_deg(out - last_heading)
        if last is not None and (last.route_id, last.direction) == (route_id, _direction(sign)) \
                and abs(turn) < 1e-6 and last.to_m == d0:  # fmt: skip
            # one leg on: the same route, the same way, from where the last one ended (two
            # junctions may put one place at two distances of a route: then two legs)
            legs[-1] = Leg(route_id, last.from_m, d1, last.direction, last.turn_deg)
        else:
            legs.append(Leg(route_id, d0, d1, _direction(sign), turn))
            turnarounds += abs(turn) > TURN_AROUND_DEG
        last_heading = heading(route_id, sign, d1)
    via = tuple(dict.fromkeys(s[0] for s in path if not s[0].startswith("@")))
    return Plan(tuple(legs), sum(g.length_m for g in legs), cost_m, turnarounds, via)


def _direction(sign: int) -> Direction:
    return "forward" if sign > 0 else "reverse"
