"""Junctions the map cannot hold: a check of found junctions against the taught odometry
(ours, not in the paper).

A junction says (route A at a) is the same place as (route B at b). One junction between
two routes fixes where B lies in A's frame (`core.network`'s rigid transform); a second one
between the same routes, or one that closes a cycle through other routes, must then put
its two ends at the same place too, within the odometry's drift. On the simulator's campus
the scan found, beside its four true junctions, four between places that look alike but lie
30-153 m apart ("south 151.6 m = mall 59.6 m"); each of those puts its two ends tens of
metres apart on the map the others make.

`check_junctions` builds the map greedily, most confident junction first (Kruskal's order
over the routes: a junction joining two groups of routes is taken, and places the second
group in the first one's frame), and tests every junction that closes a cycle: its
residual, the distance between its two ends on the map, must be within
`JunctionCheckParams.base_m` plus `per_m` of the odometry path that joins them on the map
(along the routes and through the junctions taken: the drift grows with it). Those that
are not are rejected; the caller gives the operator's the highest trust, so they come
first and are never rejected. Only positions are tested: the wrong campus junctions had
plausible headings (a route seen the other way along a parallel street).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from core.network import Junction, RouteShape, Transform2D, child_in_parent
from core.params import require_positive


@dataclass(frozen=True, slots=True)
class JunctionCheckParams:
    """How far apart a junction's two ends may lie on the map (m; ours).

    `base_m` for the junctions' own placement error (the scan placed the campus's true
    junctions within 0.07 m of each other), `per_m` of the odometry path between the two
    ends for the drift (generous: on the campus the true junctions closed their cycle
    within 0.05 m over a 324 m path; a real robot's heading drift is worse).
    """

    base_m: float = 2.0
    per_m: float = 0.05

    def __post_init__(self) -> None:
        require_positive("base_m", self.base_m)
        require_positive("per_m", self.per_m)


@dataclass(frozen=True, slots=True)
class Checked:
    """One junction's outcome: `residual_m` the distance between its two ends on the map
    made by the junctions taken before it (m; 0 when it joined two groups), `allowed_m`
    the bound it was held to, `kept` whether it is; `trust` as given."""

    junction: Junction
    residual_m: float
    allowed_m: float
    kept: bool
    trust: float = math.nan


def check_junctions(
    routes: Mapping[int, RouteShape],
    junctions: Sequence[tuple[Junction, float]],
    params: JunctionCheckParams | None = None,
) -> list[Checked]:
    """Each of `junctions` ((junction, trust) pairs: higher trust is taken first; the
    operator's should carry the highest) checked against the map of those taken before it,
    in the order checked. Junctions on routes missing from `routes` are kept unchecked."""
    p = params if params is not None else JunctionCheckParams()
    frame = {r: Transform2D() for r in routes}  # route -> its group's frame
    group = {r: r for r in routes}
    tree: dict[int, list[tuple[int, float, float]]] = {r: [] for r in routes}
    out: list[Checked] = []
    for j, trust in sorted(junctions, key=lambda jt: -jt[1]):
        a, b = j.route_a, j.route_b
        if a not in routes or b not in routes:
            out.append(Checked(j, 0.0, math.inf, True, trust))
            continue
        if group[a] != group[b]:  # joins two groups: B's group goes into A's frame
            local = child_in_parent(routes[b], routes[a], [j])
            into_a = _inverse(frame[b]).then(local).then(frame[a])
            old = group[b]
            for r in [r for r in routes if group[r] == old]:
                frame[r], group[r] = frame[r].then(into_a), group[a]
            tree[a].append((b, j.distance_a_m, j.distance_b_m))
            tree[b].append((a, j.distance_b_m, j.distance_a_m))
            out.append(Checked(j, 0.0, math.inf, True, trust))
            continue
        xa, ya = _on_map(routes[a], frame[a], j.distance_a_m)
        xb, yb = _on_map(routes[b], frame[b], j.distance_b_m)
        residual = math.hypot(xa - xb, ya - yb)
        allowed = p.base_m + p.per_m * _path_m(tree, a, j.distance_a_m, b, j.distance_b_m)
        out.append(Checked(j, residual, allowed, residual <= allowed, trust))
    return out


def _path_m(
    tree: Mapping[int, Sequence[tuple[int, float, float]]],
    a: int,
    at_m: float,
    b: int,
    to_m: float,
) -> float:
    """Length (m) of the way from route `a` at `at_m` to route `b` at `to_m` along the
    routes and through the junctions of `tree` (route -> (other route, distance here,
    distance there)); a and b are in one tree."""
    best = {a: (0.0, at_m)}  # route -> (length so far, where on it)
    queue = [a]
    while queue:
        r = queue.pop()
        length, here = best[r]
        for other, d_here, d_there in tree[r]:
            if other not in best:
                best[other] = (length + abs(d_here - here), d_there)
                queue.append(other)
    length, here = best[b]
    return length + abs(to_m - here)


def _on_map(route: RouteShape, frame: Transform2D, distance_m: float) -> tuple[float, float]:
    x, y, _ = route.pose_at(distance_m)
    return frame.apply(x, y)


def _inverse(t: Transform2D) -> Transform2D:
    """The transform undoing `t`."""
    c, s = math.cos(t.phi_rad), math.sin(t.phi_rad)
    return Transform2D(-t.phi_rad, -(c * t.tx_m + s * t.ty_m), -(-s * t.tx_m + c * t.ty_m))
