"""The simulated 2.5-D outdoor world: ground surfaces, walls, billboards, skyline and routes.

A world is flat ground (z = 0) carrying a raster of surfaces (path, gravel, grass, paving, each
with a wheel-slip factor), vertical textured walls given as 2-D segments with a height
(building facades, hedges, fences), camera-facing alpha billboards (trees, bushes, posts,
benches, bins, signs) and a far skyline at infinity. World frame: x east, y north (so the
default routes start at the origin heading +x, as DESIGN section 2 asks), z up, yaw CCW.

Named layouts (`list_worlds()`):

* ``campus`` (default): a university campus modelled on the paper's experiments (Zhang &
  Kleeman, Section V): a footpath with a building close on one side and an open lawn on the
  other, an open square in front of a campus centre (where the market of
  `server.sim.occluders` sets up), a vegetation-lined avenue, gravel paths, and a robotics
  laboratory at the end of the long route. Routes ``short`` (50 m, one sharp left turn),
  ``medium`` (322 m) and ``long`` (732 m) all start at (0, 0) heading +x. Built `indoor`
  (the `campus` realism preset), the lab has a door, a corridor and a cluttered hall that
  the long route ends in (`server.sim.lab`), and route ``lab`` (47 m) is its last stretch.
* ``plaza``: a small 60 x 60 m world with the same ``short`` route, cheap to build for tests.

The seed varies heights, facade materials, tree species and positions, props; the layout
(paths, routes, building footprints) is fixed per name. Same name + seed -> identical world.
Beyond the paper: the paper's campus is real; this one is invented but mirrors the kinds of
place the paper names (Figs 12, 17, 19, 21).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from core.types import Pose2D
from server.sim.lab import CLEAR_M as LAB_CLEAR_M
from server.sim.lab import FOOTPRINT_M as LAB_FOOTPRINT_M
from server.sim.lab import LAMP_BGR, laboratory
from server.sim.textures import TextureAtlas, build_atlas

F64 = NDArray[np.float64]

GROUND_RES_M = 0.25
_HALF_CELL = GROUND_RES_M / 2
_OUTDOOR = (0.0, False, 0, 1.5)  # a wall's base, indoor, view, and the routes' clearance (m)


@dataclass(frozen=True, slots=True)
class Surface:
    """A ground surface type and its wheel slip (fractional loss of wheel travel, 0..1)."""

    name: str
    slip: float


# surface code -> Surface; code order is the raster value
SURFACES: tuple[Surface, ...] = (
    Surface("grass", 0.06),
    Surface("gravel", 0.03),
    Surface("path", 0.0),
    Surface("paving", 0.01),
    Surface("floor", 0.0),  # indoors (`server.sim.lab`)
)
SURFACE_CODE = {s.name: i for i, s in enumerate(SURFACES)}


@dataclass(frozen=True, slots=True, eq=False)
class Walls:
    """Vertical textured wall segments (all arrays share length S).

    Attributes
    ----------
    a, b : (S, 2) end points (m). For closed buildings the outside is on the right of a -> b
        (footprints are listed counter-clockwise), which is where `normal` points.
    height : (S,) wall height above ground (m).
    material : (S,) opaque atlas tile number.
    tile_m : (S, 2) size of one texture tile along the wall and up it (m).
    u0 : (S,) texture offset along the wall (m), continuous around a building.
    double_sided : (S,) visible from both sides (fences, hedges, stalls) instead of only
        from the `normal` side.
    base : (S,) height of the wall's bottom edge (m): 0 stands on the ground, more for a
        lintel over a door (not solid for the robot).
    indoor : (S,) lit by the world's lamps (`World.lamp_bgr`), not by the sun or the sky.
    view : (S,) 0 drawn from anywhere, 1 only near an interior, 2 only far from it (a
        doorway's stand-in; not solid); see `server.sim.lab.INTERIOR_RANGE_M`.
    """

    a: F64
    b: F64
    height: F64
    material: NDArray[np.int32]
    tile_m: F64
    u0: F64
    double_sided: NDArray[np.bool_]
    base: F64
    indoor: NDArray[np.bool_]
    view: NDArray[np.int8]

    @property
    def count(self) -> int:
        return int(self.a.shape[0])

    @property
    def length(self) -> F64:
        return np.asarray(np.hypot(*(self.b - self.a).T), np.float64)

    @property
    def normal(self) -> F64:
        """(S, 2) unit outward normals (right of a -> b)."""
        d = self.b - self.a
        n = np.stack([d[:, 1], -d[:, 0]], axis=1)
        return np.asarray(n / np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-9)[:, None], np.float64)

    @property
    def solid(self) -> NDArray[np.bool_]:
        """(S,) walls the robot (and its sonar) runs into: standing on the ground and real."""
        return np.asarray((self.base <= 0.3) & (self.view != 2), bool)

    def concat(self, other: Walls) -> Walls:
        return Walls(*(np.concatenate([getattr(self, f), getattr(other, f)]) for f in _WALL_FIELDS))

    def select(self, keep: NDArray[np.bool_]) -> Walls:
        return Walls(*(getattr(self, f)[keep] for f in _WALL_FIELDS))

    @staticmethod
    def outdoor(
        a: F64,
        b: F64,
        height: F64,
        material: NDArray[np.int32],
        tile_m: F64,
        u0: F64,
        double_sided: NDArray[np.bool_],
    ) -> Walls:
        """Walls standing on the ground outdoors, drawn from anywhere."""
        n = len(height)
        zeros = (np.zeros(n), np.zeros(n, bool), np.zeros(n, np.int8))
        return Walls(a, b, height, material, tile_m, u0, double_sided, *zeros)

    @staticmethod
    def empty() -> Walls:
        return Walls.outdoor(
            np.zeros((0, 2)),
            np.zeros((0, 2)),
            np.zeros(0),
            np.zeros(0, np.int32),
            np.zeros((0, 2)),
            np.zeros(0),
            np.zeros(0, bool),
        )


_WALL_FIELDS: tuple[str, ...] = ("a", "b", "height", "material", "tile_m", "u0", "double_sided")
_WALL_FIELDS += ("base", "indoor", "view")


@dataclass(frozen=True, slots=True, eq=False)
class Roofs:
    """Ceilings over indoor areas (R of them): `rect` (R, 4) x0, y0, x1, y1 (m), `height`
    (R,) of the ceiling above the floor (m), `material` (R,) its opaque atlas tile."""

    rect: F64
    height: F64
    material: NDArray[np.int32]

    @property
    def count(self) -> int:
        return int(self.rect.shape[0])

    @staticmethod
    def empty() -> Roofs:
        return Roofs(np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int32))

    def distance_m(self, x_m: float, y_m: float) -> float:
        """Distance (m) from a point to the nearest roofed rectangle (0 under one; inf: none)."""
        if not self.count:
            return math.inf
        r = self.rect
        dx = np.maximum(np.maximum(r[:, 0] - x_m, x_m - r[:, 2]), 0.0)
        dy = np.maximum(np.maximum(r[:, 1] - y_m, y_m - r[:, 3]), 0.0)
        return float(np.hypot(dx, dy).min())


@dataclass(frozen=True, slots=True, eq=False)
class Billboards:
    """Camera-facing alpha sprites standing on the ground (all arrays share length B).

    Attributes
    ----------
    pos : (B, 2) foot position (m).
    width, height : (B,) sprite size (m).
    sprite : (B,) sprite atlas tile number.
    radius : (B,) obstacle radius (m) for sonar and clearance (trunk, post, bench half-depth).
    crown : (B, 2) shadow-casting crown: centre height and radius (m); radius 0 = no crown.
    """

    pos: F64
    width: F64
    height: F64
    sprite: NDArray[np.int32]
    radius: F64
    crown: F64

    @property
    def count(self) -> int:
        return int(self.pos.shape[0])

    def concat(self, other: Billboards) -> Billboards:
        return Billboards(
            *(
                np.concatenate([getattr(self, f), getattr(other, f)])
                for f in ("pos", "width", "height", "sprite", "radius", "crown")
            )
        )

    def select(self, keep: NDArray[np.bool_]) -> Billboards:
        return Billboards(
            *(
                getattr(self, f)[keep]
                for f in ("pos", "width", "height", "sprite", "radius", "crown")
            )
        )

    @staticmethod
    def empty() -> Billboards:
        return Billboards(
            np.zeros((0, 2)),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0, np.int32),
            np.zeros(0),
            np.zeros((0, 2)),
        )


@dataclass(frozen=True, slots=True, eq=False)
class RoutePath:
    """A taught-route polyline in world metres.

    Attributes
    ----------
    name : route name.
    waypoints : (N, 2) polyline vertices (m); corners are the route's sharp turns.
    """

    name: str
    waypoints: F64

    @property
    def length_m(self) -> float:
        d = np.diff(self.waypoints, axis=0)
        return float(np.hypot(d[:, 0], d[:, 1]).sum())

    @property
    def start_pose(self) -> Pose2D:
        """Pose at the first vertex, heading along the first segment."""
        d = self.waypoints[1] - self.waypoints[0]
        return Pose2D(
            float(self.waypoints[0, 0]),
            float(self.waypoints[0, 1]),
            math.atan2(float(d[1]), float(d[0])),
        )

    def turn_angles_deg(self) -> F64:
        """(N - 2,) signed heading change at each interior vertex (deg, CCW positive)."""
        d = np.diff(self.waypoints, axis=0)
        h = np.arctan2(d[:, 1], d[:, 0])
        return np.asarray(np.rad2deg(np.angle(np.exp(1j * np.diff(h)))), np.float64)

    def point_at(self, s_m: float) -> Pose2D:
        """Pose at arc length `s_m` along the polyline (clamped to the ends)."""
        d = np.diff(self.waypoints, axis=0)
        seg = np.hypot(d[:, 0], d[:, 1])
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        s = float(np.clip(s_m, 0.0, cum[-1]))
        i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
        f = (s - cum[i]) / max(seg[i], 1e-12)
        p = self.waypoints[i] + f * d[i]
        return Pose2D(float(p[0]), float(p[1]), math.atan2(float(d[i, 1]), float(d[i, 0])))


@dataclass(frozen=True, eq=False)
class World:
    """A complete static world. Build with `build_world`.

    Attributes
    ----------
    name, seed : layout name and seed it was built from.
    walls, billboards : static geometry.
    ground : (NY, NX) uint8 surface codes (`SURFACES`), cell (j, i) covers
        x in [x0 + i res, x0 + (i+1) res), y in [y0 + j res, ...).
    ground_origin : (x0, y0) of cell (0, 0) (m); `ground_res` cell size (m).
    skyline : (K,) tangent of the far skyline's elevation at world azimuth k * 2 pi / K
        (azimuth CCW from +x).
    routes : named routes.
    squares : name -> (4, 2) open-square corner polygons (the market's site is "market").
    footpaths : (P, 2, 2) footpath centre-line segments pedestrians walk along.
    atlas : the texture atlas (shared, cached per seed).
    roofs : ceilings over indoor areas (none outdoors-only).
    lamp_bgr : the lamps' irradiance indoors (B, G, R), the same in every weather.
    """

    name: str
    seed: int
    walls: Walls
    billboards: Billboards
    ground: NDArray[np.uint8]
    ground_origin: tuple[float, float]
    ground_res: float
    skyline: F64
    routes: dict[str, RoutePath]
    squares: dict[str, F64]
    footpaths: F64
    atlas: TextureAtlas = field(repr=False)
    roofs: Roofs = field(default_factory=Roofs.empty)
    lamp_bgr: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the ground raster (m)."""
        x0, y0 = self.ground_origin
        ny, nx = self.ground.shape
        return x0, y0, x0 + nx * self.ground_res, y0 + ny * self.ground_res

    def surface_codes(self, x_m: F64, y_m: F64) -> NDArray[np.uint8]:
        """Surface code at each point (grass outside the raster); arrays of any shape."""
        x0, y0 = self.ground_origin
        i = np.floor((np.asarray(x_m) - x0) / self.ground_res).astype(np.int64)
        j = np.floor((np.asarray(y_m) - y0) / self.ground_res).astype(np.int64)
        ny, nx = self.ground.shape
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        out = np.zeros(np.shape(i), np.uint8)
        out[inside] = self.ground[j[inside], i[inside]]
        return out

    def surface_at(self, x_m: float, y_m: float) -> Surface:
        """The ground surface (and its slip) at a point; deterministic in position."""
        if not (math.isfinite(x_m) and math.isfinite(y_m)):
            raise ValueError(f"surface_at needs finite coordinates, got ({x_m}, {y_m})")
        code = int(self.surface_codes(np.asarray(x_m), np.asarray(y_m)))
        return SURFACES[code]

    def range_at(
        self, x_m: float, y_m: float, bearing_rad_world: float, max_range_m: float
    ) -> float:
        """Distance (m) along a horizontal ray to the nearest wall or obstacle, capped.

        Parameters
        ----------
        x_m, y_m : ray origin (m).
        bearing_rad_world : ray direction in the world frame (rad, CCW from +x).
        max_range_m : returned when nothing is hit nearer.
        """
        if max_range_m <= 0:
            raise ValueError(f"max_range_m must be positive, got {max_range_m}")
        p = np.array([x_m, y_m], np.float64)
        d = np.array([math.cos(bearing_rad_world), math.sin(bearing_rad_world)])
        best = float(max_range_m)
        solid = self.walls.solid
        t = ray_segment_distances(p, d[None, :], self.walls.a[solid], self.walls.b[solid])
        if t.size:
            best = min(best, float(t.min()))
        bb = self.billboards
        if bb.count:
            rel = bb.pos - p
            along = rel @ d
            perp2 = np.einsum("ij,ij->i", rel, rel) - along**2
            r2 = bb.radius**2
            hit = (along > 0) & (perp2 <= r2) & (bb.radius > 0)
            if hit.any():
                tt = along[hit] - np.sqrt(np.maximum(r2[hit] - perp2[hit], 0.0))
                tt = tt[tt > 0]
                if tt.size:
                    best = min(best, float(tt.min()))
        return best

    def clearance_m(self, x_m: float, y_m: float) -> float:
        """Distance from a point to the nearest wall or billboard obstacle (m)."""
        p = np.array([x_m, y_m], np.float64)
        best = math.inf
        solid = self.walls.solid
        if solid.any():
            walls_a, walls_b = self.walls.a[solid], self.walls.b[solid]
            best = float(point_segment_distances(p, walls_a, walls_b).min())
        if self.billboards.count:
            dist = np.hypot(*(self.billboards.pos - p).T) - self.billboards.radius
            best = min(best, float(dist.min()))
        return best


def ray_segment_distances(p: F64, d: F64, a: F64, b: F64) -> F64:
    """Ray parameters t of rays p + t d (d (R, 2) unit) against segments a->b: (R, S), inf: none."""
    e = b - a
    w = a - p
    den = d[:, 0:1] * e[None, :, 1] - d[:, 1:2] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[None, :, 0] * e[None, :, 1] - w[None, :, 1] * e[None, :, 0]) / den
        s = (w[None, :, 0] * d[:, 1:2] - w[None, :, 1] * d[:, 0:1]) / den
    ok = (np.abs(den) > 1e-12) & (t > 1e-6) & (s >= 0) & (s <= 1)
    return np.where(ok, t, np.inf)


def point_segment_distances(p: F64, a: F64, b: F64) -> F64:
    """(S,) distance from point p to each segment a->b (m)."""
    e = b - a
    ll = np.maximum(np.einsum("ij,ij->i", e, e), 1e-12)
    s = np.clip(np.einsum("ij,ij->i", p - a, e) / ll, 0.0, 1.0)
    q = a + s[:, None] * e
    return np.asarray(np.hypot(*(p - q).T), np.float64)


# ---------------------------------------------------------------------------------------
# Layout builder


@dataclass
class _Builder:
    atlas: TextureAtlas
    rng: np.random.Generator
    seed: int = 0
    indoor: bool = False  # build the laboratory's interior (`server.sim.lab`)
    #: a, b, height, material, tile, u0, double-sided, base, indoor, view, clearance (m)
    walls: list[
        tuple[F64, F64, float, int, tuple[float, float], float, bool, float, bool, int, float]
    ] = field(default_factory=list)
    roofs: list[tuple[tuple[float, float, float, float], float, int]] = field(default_factory=list)
    floors: list[F64] = field(default_factory=list)  # drawn over paths and areas
    bills: list[tuple[tuple[float, float], float, float, int, float, tuple[float, float]]] = field(
        default_factory=list
    )
    paths: list[tuple[F64, float, str]] = field(default_factory=list)
    areas: list[tuple[F64, str]] = field(default_factory=list)
    footpaths: list[tuple[tuple[float, float], tuple[float, float]]] = field(default_factory=list)

    def mat(self, name: str) -> int:
        return self.atlas.opaque_index[name]

    def building(
        self, x0: float, y0: float, x1: float, y1: float, height: float, material: str | None = None
    ) -> None:
        """A box building on the footprint [x0, x1] x [y0, y1] (CCW corners)."""
        facades = ("facade_brick", "facade_concrete", "facade_glass", "facade_sandstone")
        name = material or facades[int(self.rng.integers(len(facades)))]
        x0, x1 = min(x0, x1), max(x0, x1)
        y0, y1 = min(y0, y1), max(y0, y1)
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]  # CCW: outside on the right
        u = 0.0
        bay = 4.0 if name != "facade_glass" else 6.0
        for k in range(4):
            a = np.array(corners[k], np.float64)
            b = np.array(corners[(k + 1) % 4], np.float64)
            self.walls.append((a, b, height, self.mat(name), (bay, 3.6), u, False, *_OUTDOOR))
            u += float(np.hypot(*(b - a)))

    def feature_wall(
        self,
        a: tuple[float, float],
        b: tuple[float, float],
        height: float,
        material: str,
        tile: tuple[float, float],
    ) -> None:
        """A single-sided decorated wall (mural, shopfront) just outside a facade."""
        self._wall(a, b, height, material, tile, double_sided=False)

    def free_wall(
        self,
        a: tuple[float, float],
        b: tuple[float, float],
        height: float,
        material: str,
        tile: tuple[float, float],
    ) -> None:
        """A double-sided wall (fence, hedge)."""
        self._wall(a, b, height, material, tile, double_sided=True)

    def _wall(
        self,
        a: tuple[float, float],
        b: tuple[float, float],
        height: float,
        material: str,
        tile: tuple[float, float],
        *,
        double_sided: bool,
    ) -> None:
        wall = (np.array(a, np.float64), np.array(b, np.float64), height, self.mat(material))
        self.walls.append((*wall, tile, 0.0, double_sided, *_OUTDOOR))

    def laboratory(self, height: float, material: str) -> None:
        """The lab of `server.sim.lab`: its walls, roof and floor."""
        lab = laboratory(np.random.default_rng([self.seed, 0x1AB]), height, material)
        for w in lab.walls:
            a, b = np.array(w.a, np.float64), np.array(w.b, np.float64)
            mat = self.mat(w.material)
            rest = (w.base_m, w.indoor, w.view, LAB_CLEAR_M)
            self.walls.append((a, b, w.height_m, mat, w.tile_m, w.u0_m, False, *rest))
        self.roofs.append((lab.roof, lab.ceiling_m, self.mat("ceiling")))
        # the cells whose centre is under the roof (the raster's pixel i is the cell
        # [i, i + 1) x res, centred half a cell on from where `cv2.fillPoly` puts it)
        x0, y0, x1, y1 = (v - _HALF_CELL for v in lab.roof)
        x1, y1 = x1 - 0.05, y1 - 0.05  # a pixel centred on the far edge is filled: not it
        self.floors.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64))

    def path(
        self,
        pts: Sequence[tuple[float, float]],
        width: float,
        surface: str = "path",
        walk: bool = True,
    ) -> None:
        arr = np.asarray(pts, np.float64)
        self.paths.append((arr, width, surface))
        if walk:
            for k in range(len(pts) - 1):
                self.footpaths.append((pts[k], pts[k + 1]))

    def area(self, x0: float, y0: float, x1: float, y1: float, surface: str) -> None:
        self.areas.append((np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64), surface))

    def tree(self, x: float, y: float, scale: float = 1.0) -> None:
        kinds = ("tree_round", "tree_tall", "tree_wide", "tree_sparse")
        k = kinds[int(self.rng.integers(len(kinds)))]
        h = float(self.rng.uniform(5.5, 9.0)) * scale
        w = h * float(self.rng.uniform(0.6, 0.85)) * (1.2 if k == "tree_wide" else 1.0)
        centre = {"tree_round": 0.62, "tree_tall": 0.55, "tree_wide": 0.68, "tree_sparse": 0.6}[k]
        self.bills.append(((x, y), w, h, self.atlas.sprite_index[k], 0.25, (h * centre, w * 0.45)))

    def bush(self, x: float, y: float) -> None:
        h = float(self.rng.uniform(1.0, 1.8))
        self.bills.append(
            ((x, y), h * 1.4, h, self.atlas.sprite_index["bush"], 0.5, (h * 0.5, h * 0.6))
        )

    def prop(self, kind: str, x: float, y: float) -> None:
        size = {
            "lamp_post": (0.35, 4.5, 0.1),
            "bollard": (0.25, 0.9, 0.12),
            "bench": (1.7, 0.85, 0.5),
            "bin": (0.55, 0.95, 0.3),
            "sign": (0.9, 2.3, 0.1),
        }[kind]
        self.bills.append(
            ((x, y), size[0], size[1], self.atlas.sprite_index[kind], size[2], (0.0, 0.0))
        )

    def tree_row(
        self, a: tuple[float, float], b: tuple[float, float], spacing: float, jitter: float = 0.6
    ) -> None:
        pa, pb = np.asarray(a, float), np.asarray(b, float)
        n = max(1, int(np.hypot(*(pb - pa)) // spacing))
        for k in range(n + 1):
            p = pa + (pb - pa) * (k / n) + self.rng.uniform(-jitter, jitter, 2)
            self.tree(float(p[0]), float(p[1]))

    def scatter_trees(self, x0: float, y0: float, x1: float, y1: float, n: int) -> None:
        for _ in range(n):
            self.tree(float(self.rng.uniform(x0, x1)), float(self.rng.uniform(y0, y1)))

    def props_along(
        self,
        a: tuple[float, float],
        b: tuple[float, float],
        side: float,
        spacing: float,
        kinds: Sequence[str],
    ) -> None:
        """Props every `spacing` m along a -> b, offset `side` m to the left (negative: right)."""
        pa, pb = np.asarray(a, float), np.asarray(b, float)
        d = pb - pa
        ln = float(np.hypot(*d))
        t = d / ln
        left = np.array([-t[1], t[0]])
        s = spacing * 0.5
        k = 0
        while s < ln:
            p = pa + t * s + left * side
            self.prop(kinds[k % len(kinds)], float(p[0]), float(p[1]))
            s += spacing
            k += 1


def _rasterise_ground(b: _Builder, bounds: tuple[float, float, float, float]) -> NDArray[np.uint8]:
    x0, y0, x1, y1 = bounds
    nx = math.ceil((x1 - x0) / GROUND_RES_M)
    ny = math.ceil((y1 - y0) / GROUND_RES_M)
    grid = np.zeros((ny, nx), np.uint8)  # grass

    def to_px(pts: F64) -> NDArray[np.int32]:
        q = (pts - np.array([x0, y0])) / GROUND_RES_M * 8.0  # 3 fractional bits
        px: NDArray[np.int32] = np.round(q).astype(np.int32)
        return px

    for poly, surface in b.areas:
        cv2.fillPoly(grid, [to_px(poly)], SURFACE_CODE[surface], lineType=cv2.LINE_8, shift=3)
    for pts, width, surface in b.paths:
        thick = max(1, round(width / GROUND_RES_M))
        cv2.polylines(
            grid,
            [to_px(pts)],
            False,
            SURFACE_CODE[surface],
            thickness=thick,
            lineType=cv2.LINE_8,
            shift=3,
        )
    for poly in b.floors:
        cv2.fillPoly(grid, [to_px(poly)], SURFACE_CODE["floor"], lineType=cv2.LINE_8, shift=3)
    return grid


def _skyline(rng: np.random.Generator, n: int = 2048) -> F64:
    """Far skyline: rolling tree-covered hills plus a few distant towers (tan elevation)."""
    az = np.arange(n) * 2 * np.pi / n
    el = np.full(n, math.radians(1.2))
    for k, amp in (
        (1, 0.6),
        (2, 0.5),
        (3, 0.4),
        (5, 0.3),
        (9, 0.25),
        (17, 0.2),
        (33, 0.15),
        (71, 0.1),
    ):
        el += math.radians(amp) * np.sin(k * az + rng.uniform(0, 2 * np.pi))
    # tree-top roughness
    el += math.radians(0.25) * np.convolve(rng.standard_normal(n), np.ones(5) / 5, mode="same")
    for _ in range(6):
        c = rng.uniform(0, 2 * np.pi)
        w = rng.uniform(0.01, 0.04)
        h = math.radians(rng.uniform(3.0, 7.0))
        inside = np.abs(np.angle(np.exp(1j * (az - c)))) < w
        el = np.where(inside, np.maximum(el, h), el)
    tan_el: F64 = np.tan(np.maximum(el, math.radians(0.3)))
    return tan_el


def _layout_campus(b: _Builder) -> tuple[dict[str, F64], dict[str, F64], tuple[float, ...]]:
    rng = b.rng

    def h(lo: float, hi: float) -> float:
        return float(rng.uniform(lo, hi))

    # --- footpaths (route corridors first) -------------------------------------------
    b.path([(-60, 0), (80, 0)], 3.0, "path")  # the mall
    b.path([(125, 0), (230, 0)], 3.0, "path")  # vegetation-lined avenue
    b.path([(30, 0), (30, 100)], 2.5, "path")  # between B1 and B2
    b.path([(140, 0), (140, -50)], 2.5, "gravel")
    b.path([(150, -50), (55, -50)], 2.5, "path")
    b.path([(60, -50), (60, -18), (35, -18)], 2.0, "gravel")
    b.path([(200, -10), (200, 110)], 3.0, "path")
    b.path([(215, 100), (-55, 100)], 3.5, "path")  # the long avenue
    b.path([(-40, 115), (-40, -70)], 2.5, "path")  # the green corridor
    lab_door_x = LAB_FOOTPRINT_M[0] if b.indoor else -6.0  # the lab's door, or its old wall
    b.path([(-50, -60), (lab_door_x, -60)], 2.5, "path")  # to the lab
    b.path([(100, 22), (100, 100)], 3.0, "path", walk=True)
    b.area(80, -22, 125, 22, "paving")  # the open square
    b.area(lab_door_x - 6, -64, lab_door_x + 2, -56, "paving")  # lab forecourt

    # --- buildings -----------------------------------------------------------------
    b.building(-32, 5, -6, 24, h(8, 12))  # B0 behind the start
    b.building(0, 5, 24, 26, h(12, 16), "facade_brick")  # B1: close on the left of the mall
    b.building(36, 5, 72, 24, h(9, 12), "facade_concrete")  # B2
    b.feature_wall((44, 4.99), (60, 4.99), 3.8, "facade_mural", (8.0, 3.8))
    b.building(78, 28, 128, 50, h(14, 18), "facade_glass")  # campus centre on the square
    b.feature_wall((88, 27.99), (118, 27.99), 3.6, "facade_shopfront", (5.0, 3.6))
    b.building(128, 8, 150, 24, h(7, 10))
    b.building(146, -12, 170, -44, h(10, 14), "facade_sandstone")  # close on the left going south
    b.building(70, -58, 96, -78, h(8, 12))
    b.building(104, -58, 132, -74, h(9, 13))
    b.building(172, 20, 192, 48, h(10, 15))
    b.building(172, 56, 192, 88, h(12, 18), "facade_concrete")
    b.building(150, 108, 190, 126, h(10, 14))
    b.building(100, 108, 140, 130, h(12, 16), "facade_brick")
    b.building(40, 108, 88, 122, h(9, 12))
    b.building(-30, 108, 28, 128, h(14, 20), "facade_glass")
    lab_height = h(6, 8)
    if b.indoor:  # the long route ends inside (`server.sim.lab`)
        b.laboratory(lab_height, "facade_concrete")
    else:  # closed, its door 3 m past the long route's end
        b.building(-5, -50, 22, -74, lab_height, "facade_concrete")  # robotics laboratory
    b.building(36, 30, 70, 60, h(10, 14))
    b.building(-30, 40, 16, 70, h(8, 12), "facade_sandstone")

    # --- hedges and fences ---------------------------------------------------------
    b.free_wall((126, -3.2), (136, -3.2), 1.1, "hedge", (2.0, 1.1))
    b.free_wall((144, -3.2), (196, -3.2), 1.1, "hedge", (2.0, 1.1))
    b.free_wall((126, 3.2), (196, 3.2), 1.1, "hedge", (2.0, 1.1))
    b.free_wall((206, 20), (206, 90), 1.6, "fence", (3.0, 1.6))
    b.free_wall((-34, -55), (-34, -20), 1.0, "hedge", (2.0, 1.0))

    # --- vegetation --------------------------------------------------------------
    b.tree_row((127, -5.5), (196, -5.5), 7.0)  # avenue, both sides
    b.tree_row((127, 5.5), (196, 5.5), 7.0)
    b.tree_row((-44, 95), (-44, -55), 6.5)  # green corridor
    b.tree_row((-36, 95), (-36, -55), 6.5)
    b.tree_row((150, -54.5), (60, -54.5), 9.0)
    b.scatter_trees(2, -45, 75, -8, 26)  # the open lawn south of the mall
    b.scatter_trees(-20, 75, 195, 95, 40)  # parkland south of the long avenue
    b.scatter_trees(210, -40, 260, 120, 30)  # open field east
    b.scatter_trees(-75, -90, -50, 120, 30)
    b.scatter_trees(80, -48, 135, -30, 10)
    for bush_x in range(-20, 200, 11):
        b.bush(float(bush_x) + h(-2, 2), 95.5 + h(-0.5, 0.5))

    # --- props ----------------------------------------------------------------------
    b.props_along((-40, 0), (78, 0), -2.6, 15.0, ("lamp_post", "bench", "lamp_post", "bin"))
    b.props_along((200, 2), (200, 98), -2.6, 18.0, ("lamp_post", "sign", "lamp_post", "bench"))
    b.props_along((198, 100), (-38, 100), -2.8, 16.0, ("lamp_post", "bench", "bin"))
    b.props_along((140, -2), (140, -48), 2.2, 12.0, ("bollard",))
    for x in (84.0, 121.0):
        for y in (-18.0, 18.0):
            b.prop("lamp_post", x, y)

    routes = {
        "short": np.array([(0, 0), (30, 0), (30, 20)], np.float64),
        "medium": np.array(
            [(0, 0), (140, 0), (140, -50), (60, -50), (60, -18), (40, -18)], np.float64
        ),
        "long": np.array(
            [(0, 0), (200, 0), (200, 100), (-40, 100), (-40, -60), (-8, -60)], np.float64
        ),
        # a network of four routes on the corridors above (issue 16; no scene changes):
        # the mall, and three that start where another ends
        "mall": np.array([(0, 0), (140, 0)], np.float64),
        "south": np.array([(140, 0), (140, -50), (60, -50), (60, -18), (40, -18)], np.float64),
        "east": np.array([(140, 0), (200, 0), (200, 100)], np.float64),
        "north": np.array([(200, 100), (-40, 100)], np.float64),
    }
    if b.indoor:  # the long route's last 47 m: a corner, the lab's door, corridor and hall
        routes["lab"] = np.array([(-40, -45), (-40, -60), (-8, -60)], np.float64)
    squares = {"market": np.array([(80, -22), (125, -22), (125, 22), (80, 22)], np.float64)}
    return routes, squares, (-90.0, -100.0, 275.0, 145.0)


def _layout_plaza(b: _Builder) -> tuple[dict[str, F64], dict[str, F64], tuple[float, ...]]:
    rng = b.rng
    b.path([(-15, 0), (45, 0)], 3.0, "path")
    b.path([(30, -10), (30, 40)], 2.5, "gravel")
    b.area(8, -16, 24, -4, "paving")
    b.building(0, 5, 24, 22, float(rng.uniform(10, 14)), "facade_brick")
    b.building(36, 5, 50, 30, float(rng.uniform(8, 11)), "facade_concrete")
    b.building(-14, -30, 6, -10, float(rng.uniform(6, 9)), "facade_glass")
    b.feature_wall((6, 4.99), (20, 4.99), 3.8, "facade_mural", (7.0, 3.8))
    b.free_wall((34, 32), (34, 44), 1.2, "hedge", (2.0, 1.2))
    b.scatter_trees(8, -28, 45, -6, 8)
    b.tree_row((26.5, 24), (26.5, 40), 6.0)
    b.props_along((-12, 0), (44, 0), -2.5, 12.0, ("lamp_post", "bench"))
    routes = {
        "short": np.array([(0, 0), (30, 0), (30, 20)], np.float64),
        # a network of three routes on the short route's corridor (issue 16), one of them
        # taught the other way: every junction at (15, 0) or (30, 0)
        "west": np.array([(0, 0), (15, 0)], np.float64),
        "corner-back": np.array([(30, 20), (30, 0), (15, 0)], np.float64),
        "east": np.array([(15, 0), (30, 0)], np.float64),
    }
    squares = {"market": np.array([(8, -16), (24, -16), (24, -4), (8, -4)], np.float64)}
    return routes, squares, (-30.0, -40.0, 60.0, 50.0)


_LAYOUTS = {"campus": _layout_campus, "plaza": _layout_plaza}


def list_worlds() -> list[str]:
    """Names accepted by `build_world`."""
    return sorted(_LAYOUTS)


def _clear_routes(
    bills: Billboards, routes: dict[str, F64], footpaths: F64, clear_m: float
) -> Billboards:
    """Drop billboards whose obstacle comes within `clear_m` of a route or footpath centre line."""
    segs_a = [footpaths[:, 0]]
    segs_b = [footpaths[:, 1]]
    for pts in routes.values():
        segs_a.append(pts[:-1])
        segs_b.append(pts[1:])
    a = np.concatenate(segs_a)
    b = np.concatenate(segs_b)
    keep = np.ones(bills.count, bool)
    for k in range(bills.count):
        d = point_segment_distances(bills.pos[k], a, b).min()
        keep[k] = d - bills.radius[k] >= clear_m
    return bills.select(keep)


def _clear_walls_check(walls: Walls, routes: dict[str, F64], clear_m: F64) -> None:
    """Every route keeps each solid wall's clearance (m; the lab's door and corridor are
    narrower than the campus's 1.5 m)."""
    solid = walls.solid
    walls, clear_m = walls.select(solid), clear_m[solid]
    if not walls.count:
        return
    for name, pts in routes.items():
        for k in range(len(pts) - 1):
            for s in np.linspace(0.0, 1.0, int(np.hypot(*(pts[k + 1] - pts[k]))) * 2 + 2):
                q = pts[k] + s * (pts[k + 1] - pts[k])
                d = point_segment_distances(q, walls.a, walls.b)
                if (d < clear_m).any():
                    near = f"{d.min():.2f} m from a wall at {q}"
                    raise AssertionError(f"route {name!r} passes {near}")


def build_world(name: str = "campus", seed: int = 0, *, indoor: bool = False) -> World:
    """Build the named world layout with seed-dependent detail; `indoor` builds the campus's
    laboratory with its interior (`server.sim.lab`; the `campus` realism preset), so that
    the long route ends inside it, instead of the closed building beyond the route's end.

    Raises
    ------
    ValueError
        For an unknown name (the message lists `list_worlds()`).
    """
    if name not in _LAYOUTS:
        raise ValueError(f"unknown world {name!r}; valid worlds: {', '.join(list_worlds())}")
    if not isinstance(seed, int | np.integer):
        raise TypeError(f"seed must be an int, got {type(seed).__name__}")
    atlas = build_atlas(0)  # textures are shared by every seed (the seed varies the layout detail)
    rng = np.random.default_rng([int(seed), 0x3071D])
    builder = _Builder(atlas=atlas, rng=rng, seed=int(seed), indoor=indoor)
    routes, squares, bounds = _LAYOUTS[name](builder)

    w = builder.walls
    walls = Walls(
        a=np.array([x[0] for x in w], np.float64).reshape(-1, 2),
        b=np.array([x[1] for x in w], np.float64).reshape(-1, 2),
        height=np.array([x[2] for x in w], np.float64),
        material=np.array([x[3] for x in w], np.int32),
        tile_m=np.array([x[4] for x in w], np.float64).reshape(-1, 2),
        u0=np.array([x[5] for x in w], np.float64),
        double_sided=np.array([x[6] for x in w], bool),
        base=np.array([x[7] for x in w], np.float64),
        indoor=np.array([x[8] for x in w], bool),
        view=np.array([x[9] for x in w], np.int8),
    )
    roofs = Roofs(
        np.array([r[0] for r in builder.roofs], np.float64).reshape(-1, 4),
        np.array([r[1] for r in builder.roofs], np.float64),
        np.array([r[2] for r in builder.roofs], np.int32),
    )
    bl = builder.bills
    bills = Billboards(
        pos=np.array([x[0] for x in bl], np.float64).reshape(-1, 2),
        width=np.array([x[1] for x in bl], np.float64),
        height=np.array([x[2] for x in bl], np.float64),
        sprite=np.array([x[3] for x in bl], np.int32),
        radius=np.array([x[4] for x in bl], np.float64),
        crown=np.array([x[5] for x in bl], np.float64).reshape(-1, 2),
    )
    footpaths = np.array(builder.footpaths, np.float64).reshape(-1, 2, 2)
    bills = _clear_routes(bills, routes, footpaths, clear_m=1.4)
    if roofs.count:  # nothing grows indoors
        bills = bills.select(np.array([roofs.distance_m(*p) > 0.5 for p in bills.pos], bool))
    _clear_walls_check(walls, routes, np.array([x[10] for x in w], np.float64))
    ground = _rasterise_ground(builder, bounds)  # type: ignore[arg-type]
    return World(
        name=name,
        seed=int(seed),
        walls=walls,
        billboards=bills,
        ground=ground,
        ground_origin=(bounds[0], bounds[1]),
        ground_res=GROUND_RES_M,
        skyline=_skyline(np.random.default_rng([int(seed), 0x5C7])),
        routes={k: RoutePath(k, v) for k, v in routes.items()},
        squares=squares,
        footpaths=footpaths,
        atlas=atlas,
        roofs=roofs,
        lamp_bgr=LAMP_BGR if roofs.count else (0.0, 0.0, 0.0),
    )
