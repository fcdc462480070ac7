"""A world changed between teaching and repeating (issue 17; beyond the paper).

The paper's repeats ran days to months after teaching on a real campus, where benches and
bins move, cars park and leave and trees lose their leaves; its experiments do not measure
that, and the simulator's world stood still. `changed_world` gives the world of a later
visit, seeded and reproducible, from the taught one:

- `structure` (0..1): each movable thing (bench, bin, sign) is, with this probability,
  moved 0.5-3 m (half of them) or taken away (the other half); and this fraction of their
  number is added: parked cars, bicycles, bins and benches 2-5 m beside the routes. Nothing
  moved or added comes within `ROUTE_CLEAR_M` of a route or footpath centre line (the
  robot's corridor stays free, as in the taught world), inside a wall or indoors.
- `foliage`, `grass_dry`, `wet`: the season and the weather (`server.sim.seasons`); a
  tree's shadow shrinks with its leaves.
- `clouds`: the fraction of the time clouds hide the sun during the repeat
  (`server.sim.clouds`: the renderer's, not the world's; `SimHardware` passes it on).
Lamp posts, bollards, trees, walls and the ground stay where they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from server.sim.seasons import seasonal_atlas
from server.sim.validation import require_fractions
from server.sim.world import Billboards, World, point_segment_distances

F64 = NDArray[np.float64]

#: Things that move between visits.
MOVABLE = ("bench", "bin", "sign")
#: Things a later visit finds, with their (width, height, obstacle radius) in m.
ADDED: dict[str, tuple[float, float, float]] = {
    "car": (4.3, 1.5, 1.0),
    "bike": (1.8, 1.1, 0.4),
    "bin": (0.55, 0.95, 0.3),
    "bench": (1.7, 0.85, 0.5),
}
#: Clearance (m) from route and footpath centre lines to a thing's edge (the world's own).
ROUTE_CLEAR_M = 1.4
#: Clearance (m) from walls to a thing's edge.
WALL_CLEAR_M = 0.3
#: Placement attempts per thing before it stays (moved) or is not added.
ATTEMPTS = 12


@dataclass(frozen=True, slots=True)
class WorldChange:
    """What differs on a later visit (module docstring); the defaults change nothing."""

    structure: float = 0.0
    foliage: float = 1.0
    grass_dry: float = 0.0
    wet: float = 0.0
    clouds: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        require_fractions(self, ("structure", "foliage", "grass_dry", "wet", "clouds"))

    @property
    def is_identity(self) -> bool:
        """The world is the taught one (`clouds` aside: they are the renderer's)."""
        return self.structure == 0 and self.foliage == 1 and self.grass_dry == 0 and self.wet == 0


def _corridors(world: World) -> tuple[F64, F64]:
    """(a, b) end points of every route and footpath centre-line segment."""
    a = [p.waypoints[:-1] for p in world.routes.values()] + [world.footpaths[:, 0]]
    b = [p.waypoints[1:] for p in world.routes.values()] + [world.footpaths[:, 1]]
    return np.concatenate(a), np.concatenate(b)


class _Placer:
    """Whether a thing of some radius may stand at a point (clear of corridors and walls)."""

    def __init__(self, world: World) -> None:
        self.corridor_a, self.corridor_b = _corridors(world)
        self.walls = world.walls
        self.roofs = world.roofs
        x0, y0, x1, y1 = world.bounds
        self.bounds = (x0 + 1.0, y0 + 1.0, x1 - 1.0, y1 - 1.0)

    def free(self, p: F64, radius: float) -> bool:
        x0, y0, x1, y1 = self.bounds
        if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
            return False
        corridor = point_segment_distances(p, self.corridor_a, self.corridor_b).min()
        if corridor - radius < ROUTE_CLEAR_M or self.roofs.distance_m(p[0], p[1]) <= radius:
            return False  # clear of the routes, and no car parks indoors
        w = self.walls
        return not w.count or point_segment_distances(p, w.a, w.b).min() - radius >= WALL_CLEAR_M


def _moved_and_removed(
    bills: Billboards, movable: NDArray[np.bool_], structure: float,
    placer: _Placer, rng: np.random.Generator,
) -> tuple[Billboards, int]:  # fmt: skip
    """`bills` with each movable one moved or removed with probability `structure`; and how
    many were movable."""
    pos = bills.pos.copy()
    keep = np.ones(bills.count, bool)
    for k in np.flatnonzero(movable):
        if rng.random() >= structure:
            continue
        if rng.random() < 0.5:
            keep[k] = False
            continue
        for _ in range(ATTEMPTS):
            angle, dist = rng.uniform(0, 2 * math.pi), rng.uniform(0.5, 3.0)
            p = pos[k] + dist * np.array([math.cos(angle), math.sin(angle)])
            if placer.free(p, float(bills.radius[k])):
                pos[k] = p
                break
    moved = replace(bills, pos=pos).select(keep)
    return moved, int(movable.sum())


def _added(world: World, count: int, placer: _Placer, rng: np.random.Generator) -> Billboards:
    """`count` new things (`ADDED`) 2-5 m to either side of random points on the routes."""
    routes = list(world.routes.values())
    lengths = np.array([r.length_m for r in routes])
    kinds = tuple(ADDED)
    rows: list[tuple[F64, float, float, int, float]] = []
    for _ in range(count):
        kind = kinds[int(rng.integers(len(kinds)))]
        width, height, radius = ADDED[kind]
        for _ in range(ATTEMPTS):
            route = routes[int(rng.choice(len(routes), p=lengths / lengths.sum()))]
            at = route.point_at(float(rng.uniform(0.0, route.length_m)))
            side = float(rng.choice([-1.0, 1.0])) * (rng.uniform(2.0, 5.0) + radius)  # to its edge
            c, s = math.cos(at.theta_rad), math.sin(at.theta_rad)
            p = np.array([at.x_m - side * s, at.y_m + side * c])
            if placer.free(p, radius):
                rows.append((p, width, height, world.atlas.sprite_index[kind], radius))
                break
    if not rows:
        return Billboards.empty()
    return Billboards(
        pos=np.array([r[0] for r in rows], np.float64),
        width=np.array([r[1] for r in rows], np.float64),
        height=np.array([r[2] for r in rows], np.float64),
        sprite=np.array([r[3] for r in rows], np.int32),
        radius=np.array([r[4] for r in rows], np.float64),
        crown=np.zeros((len(rows), 2), np.float64),
    )


def changed_world(world: World, change: WorldChange) -> World:
    """The world of a later visit (module docstring); `world` itself when nothing changes."""
    if change.is_identity:
        return world
    rng = np.random.default_rng([world.seed, change.seed, 0xC4A6E])
    bills = world.billboards
    if change.structure > 0:
        placer = _Placer(world)
        index = world.atlas.sprite_index
        movable = np.isin(bills.sprite, [index[k] for k in MOVABLE])
        bills, n_movable = _moved_and_removed(bills, movable, change.structure, placer, rng)
        bills = bills.concat(_added(world, round(change.structure * n_movable), placer, rng))
    if change.foliage < 1:
        leafy = bills.crown[:, 1] > 0
        crown = bills.crown.copy()
        crown[leafy, 1] *= math.sqrt(change.foliage)  # the shadow's area goes with the leaves
        bills = replace(bills, crown=crown)
    atlas = seasonal_atlas(0, change.foliage, change.grass_dry, change.wet)
    return replace(world, billboards=bills, atlas=atlas)
