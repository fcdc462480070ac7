"""Dynamic occluders: pedestrians that walk deterministically in time, and a market of stalls.

The paper's Figure 16 shows crowds occluding large parts of the panorama and Figure 21 a
market set up in the square in front of the campus centre that was not there when the route
was taught. Here:

* a `Pedestrian` walks back and forth along one footpath segment, offset to one side of its
  centre line, at constant speed; its position is a pure function of time (`position_at`);
* `market_stalls(world)` returns stall walls (striped canopies over goods) lined up along the
  footpath through the world's ``market`` square, plus standing shoppers;
* `Occluders` bundles what a `Renderer` run shows: a pedestrian set and whether the market is
  up. `Occluders()` (the default) is an empty scene, as at teaching.

Everything is seeded; nothing reads global random state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from server.sim.world import Walls, World

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Pedestrian:
    """One walker.

    Attributes
    ----------
    a, b : (x, y) ends of the footpath segment walked (m).
    offset_m : lateral offset from the centre line (m, left of a -> b positive).
    speed_mps : walking speed (m/s); 0 for someone standing still.
    phase_s : time offset (s) of the walk cycle.
    person : sprite variant (0..7).
    height_m, width_m : billboard size (m).
    """

    a: tuple[float, float]
    b: tuple[float, float]
    offset_m: float
    speed_mps: float
    phase_s: float
    person: int
    height_m: float = 1.75
    width_m: float = 0.55

    def position_at(self, t_s: float) -> tuple[float, float, int]:
        """(x, y, walk frame 0/1) at time `t_s` (s): ping-pong along the segment."""
        ax, ay = self.a
        bx, by = self.b
        ln = math.hypot(bx - ax, by - ay)
        if ln < 1e-9:
            return ax, ay, 0
        dist = self.speed_mps * (t_s + self.phase_s)
        s = dist % (2 * ln)
        s = s if s <= ln else 2 * ln - s
        tx, ty = (bx - ax) / ln, (by - ay) / ln
        x = ax + tx * s - ty * self.offset_m
        y = ay + ty * s + tx * self.offset_m
        frame = int(dist / 0.7) % 2 if self.speed_mps > 0 else 0
        return x, y, frame


@dataclass(frozen=True, slots=True)
class Occluders:
    """What moves or was added since teaching.

    Attributes
    ----------
    pedestrians : walkers and shoppers.
    market : the market stalls stand in the world's ``market`` square.
    market_seed : seed for stall layout and shoppers.
    """

    pedestrians: tuple[Pedestrian, ...] = ()
    market: bool = False
    market_seed: int = 0

    def positions_at(self, t_s: float) -> tuple[F64, NDArray[np.int64], F64]:
        """(P, 2) positions, (P,) sprite variants (person * 2 + frame), (P, 2) width/height."""
        n = len(self.pedestrians)
        pos = np.zeros((n, 2))
        var = np.zeros(n, np.int64)
        size = np.zeros((n, 2))
        for k, p in enumerate(self.pedestrians):
            x, y, f = p.position_at(t_s)
            pos[k] = (x, y)
            var[k] = p.person * 2 + f
            size[k] = (p.width_m, p.height_m)
        return pos, var, size

    def obstacles_at(self, t_s: float, radius_m: float = 0.25) -> tuple[F64, F64]:
        """Pedestrians as sonar obstacles at `t_s`: (P, 2) centres (m) and (P,) radii (m).

        The market's stalls are walls: `market_stalls(world)[0]` (not in `world.walls`).
        """
        pos, _, _ = self.positions_at(t_s)
        return pos, np.full(pos.shape[0], radius_m)


def crowd(
    world: World,
    n: int,
    *,
    seed: int = 0,
    near: tuple[float, float] | None = None,
    radius_m: float = 60.0,
    min_offset_m: float = 1.0,
) -> tuple[Pedestrian, ...]:
    """`n` pedestrians on the world's footpaths (optionally only those within `radius_m` of `near`).

    Walkers keep at least `min_offset_m` to the side of the centre line, so they pass beside
    a robot on the path rather than through it.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    rng = np.random.default_rng([seed, 0xC40D])
    segs = world.footpaths
    if near is not None and len(segs):
        mid = segs.mean(axis=1)
        keep = np.hypot(*(mid - np.asarray(near)).T) < radius_m
        segs = segs[keep] if keep.any() else segs
    if len(segs) == 0:
        return ()
    lengths = np.hypot(*(segs[:, 1] - segs[:, 0]).T)
    prob = lengths / lengths.sum()
    out = []
    for _ in range(n):
        k = int(rng.choice(len(segs), p=prob))
        side = 1.0 if rng.random() < 0.5 else -1.0
        out.append(
            Pedestrian(
                a=(float(segs[k, 0, 0]), float(segs[k, 0, 1])),
                b=(float(segs[k, 1, 0]), float(segs[k, 1, 1])),
                offset_m=side * float(rng.uniform(min_offset_m, min_offset_m + 1.5)),
                speed_mps=float(rng.uniform(0.9, 1.5)),
                phase_s=float(rng.uniform(0, 500)),
                person=int(rng.integers(8)),
                height_m=float(rng.uniform(1.55, 1.9)),
                width_m=float(rng.uniform(0.5, 0.62)),
            )
        )
    return tuple(out)


def market_stalls(world: World, *, seed: int = 0) -> tuple[Walls, tuple[Pedestrian, ...]]:
    """Stall walls and standing shoppers in the world's ``market`` square.

    Stalls (3 m x 2.5 m, 2.4 m tall, striped canopy) line both sides of every footpath crossing
    the square, fronts 2.2 m from its centre line, so the robot's path stays clear.
    """
    if "market" not in world.squares:
        return Walls.empty(), ()
    rng = np.random.default_rng([seed, 0x3A4C])
    sq = world.squares["market"]
    x0, y0 = sq.min(axis=0)
    x1, y1 = sq.max(axis=0)
    atlas = world.atlas
    mats = [atlas.opaque_index[n] for n in ("stall_red", "stall_blue", "stall_green")]
    a_list, b_list, mat, u0 = [], [], [], []
    shoppers: list[Pedestrian] = []
    # stalls along the east-west centre line of the square (the footpath through it)
    yc = 0.5 * (y0 + y1)
    for side in (-1.0, 1.0):
        for row in (0, 1):
            front = yc + side * (2.2 + row * 6.0)
            back = front + side * 2.5
            x = x0 + 3.0
            while x + 3.0 < x1 - 2.0:
                m = mats[int(rng.integers(len(mats)))]
                lo, hi = min(front, back), max(front, back)
                # CCW footprint: outward normals on the right of each edge
                corners = [(x, lo), (x + 3.0, lo), (x + 3.0, hi), (x, hi)]
                for k in range(4):
                    a_list.append(corners[k])
                    b_list.append(corners[(k + 1) % 4])
                    mat.append(m)
                    u0.append(0.0)
                if rng.random() < 0.8:
                    sx = x + float(rng.uniform(0.5, 2.5))
                    sy = front - side * float(rng.uniform(0.5, 1.0))
                    shoppers.append(
                        Pedestrian(
                            a=(sx - 0.3, sy),
                            b=(sx + 0.3, sy),
                            offset_m=0.0,
                            speed_mps=0.15,
                            phase_s=float(rng.uniform(0, 20)),
                            person=int(rng.integers(8)),
                            height_m=float(rng.uniform(1.55, 1.9)),
                        )
                    )
                x += 3.0 + float(rng.uniform(0.8, 1.6))
    n = len(a_list)
    walls = Walls.outdoor(
        a=np.asarray(a_list, np.float64).reshape(-1, 2),
        b=np.asarray(b_list, np.float64).reshape(-1, 2),
        height=np.full(n, 2.4),
        material=np.asarray(mat, np.int32),
        tile_m=np.tile([3.0, 2.4], (n, 1)).astype(np.float64),
        u0=np.asarray(u0, np.float64),
        double_sided=np.zeros(n, bool),
    )
    return walls, tuple(shoppers)
