"""Terrain: a seeded height field over the world and the robot's attitude on it.

The world's ground stays the rendering plane z = 0 (heights are centimetres to decimetres,
so the scene's geometry hardly changes); what the terrain changes is the robot: its four
wheels rest on the height field, so it pitches and rolls, the camera on its mast tilts with
it (`server.sim.camera_motion`) and rough patches jolt it and make its wheels slip
(`server.sim.robot_model`).

The height field (m) on the world's ground raster (`World.ground_res`, 0.25 m cells) is the
sum of

* gentle slopes: smooth noise with wavelength `slope_wavelength_m` and standard deviation
  `slope_m`;
* kerbs: paved surfaces (path, paving, and a building's floor) stand `kerb_m` above grass
  and gravel, so every edge between them is a step;
* bumps: isolated Gaussian bumps (roots, cracks, patched tarmac) of height `bump_m`, about
  `bumps_per_100m2` per 100 m^2;
* rough grass: cell-scale noise of standard deviation `rough_m` over the fraction
  `rough_fraction` of the grass (patches a few metres across); the same patches carry the
  extra wheel slip `rough_slip` (`Terrain.slip_scale_at`).

Every part is multiplied by `amplitude` (0 = flat, 1 = the campus preset). Same world,
parameters and seed -> the same terrain. Attitude convention REP-103: roll about the
forward axis (positive = left side up), pitch about the left axis (positive = nose down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from core.types import Pose2D
from server.sim.validation import require_non_negative
from server.sim.world import SURFACE_CODE, World

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

#: Pioneer P3-AT wheel contact geometry: axle to axle (m) and wheel centre to centre (m).
WHEELBASE_M = 0.268
WHEEL_TRACK_M = 0.41


@dataclass(frozen=True, slots=True)
class TerrainParams:
    """Parameters of the height field (see the module docstring); lengths in metres.

    Attributes
    ----------
    amplitude : scale of every part below (0 = flat ground, today's world).
    slope_m : standard deviation of the gentle slopes (m).
    slope_wavelength_m : their horizontal scale (m).
    kerb_m : step of paved surfaces above grass and gravel (m).
    bump_m : height of one bump (m).
    bumps_per_100m2 : bump density on paved ground (per 100 m^2).
    rough_m : standard deviation of the rough grass's cell-scale height noise (m).
    rough_fraction : fraction of the grass that is rough (0..1).
    rough_slip : half-normal scale of the extra wheel slip on rough patches (fraction).
    """

    amplitude: float = 0.0
    slope_m: float = 0.25
    slope_wavelength_m: float = 30.0
    kerb_m: float = 0.03
    bump_m: float = 0.025
    bumps_per_100m2: float = 1.5
    rough_m: float = 0.012
    rough_fraction: float = 0.35
    rough_slip: float = 0.02

    def __post_init__(self) -> None:
        require_non_negative(self)
        if self.rough_fraction > 1:
            raise ValueError(f"rough_fraction must be <= 1, got {self.rough_fraction}")
        if self.slope_wavelength_m <= 0:
            raise ValueError("slope_wavelength_m must be positive")


@dataclass(frozen=True, slots=True)
class Attitude:
    """The robot's attitude on the ground: `pitch_rad` (nose down +), `roll_rad` (left side
    up +), `z_m` height of the body centre's ground (m)."""

    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    z_m: float = 0.0


FLAT = Attitude()
#: wheel contact points in the body frame (m): front-left, front-right, rear-left, rear-right
_WHEELS = tuple(
    (fx * WHEELBASE_M, ly * WHEEL_TRACK_M)
    for fx, ly in ((0.5, 0.5), (0.5, -0.5), (-0.5, 0.5), (-0.5, -0.5))
)


@dataclass(frozen=True, eq=False)
class Terrain:
    """A height field and a roughness map on a regular grid.

    Attributes
    ----------
    height : (NY, NX) float32 ground height (m) at cell centres.
    rough : (NY, NX) float32 roughness 0..1 (1 = fully rough grass).
    origin : (x0, y0) of cell (0, 0)'s corner (m).
    res_m : cell size (m).
    rough_slip : extra wheel slip scale on fully rough ground (fraction).
    """

    height: F32
    rough: F32
    origin: tuple[float, float]
    res_m: float
    rough_slip: float = 0.0

    @staticmethod
    def plane(grade_x: float, grade_y: float, *, size_m: float = 40.0) -> Terrain:
        """A tilted plane z = grade_x x + grade_y y around the origin (tests, demos)."""
        res = 0.25
        n = int(size_m / res)
        x0 = -size_m / 2
        c = x0 + (np.arange(n) + 0.5) * res
        h = grade_x * c[None, :] + grade_y * c[:, None]
        return Terrain(h.astype(np.float32), np.zeros((n, n), np.float32), (x0, x0), res)

    def height_at(self, x_m: F64 | float, y_m: F64 | float) -> F64:
        """Bilinear ground height (m) at points (any shape; edge cells beyond the grid)."""
        ny, nx = self.height.shape
        fx = (np.asarray(x_m, np.float64) - self.origin[0]) / self.res_m - 0.5
        fy = (np.asarray(y_m, np.float64) - self.origin[1]) / self.res_m - 0.5
        fx = np.clip(fx, 0.0, nx - 1.000001)
        fy = np.clip(fy, 0.0, ny - 1.000001)
        i, j = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
        ax, ay = fx - i, fy - j
        h = self.height
        top = h[j, i] * (1 - ax) + h[j, i + 1] * ax
        bot = h[j + 1, i] * (1 - ax) + h[j + 1, i + 1] * ax
        return np.asarray(top * (1 - ay) + bot * ay, np.float64)

    def rough_at(self, x_m: float, y_m: float) -> float:
        """Roughness 0..1 of the cell holding (x_m, y_m) (0 outside the grid)."""
        ny, nx = self.rough.shape
        i = math.floor((x_m - self.origin[0]) / self.res_m)
        j = math.floor((y_m - self.origin[1]) / self.res_m)
        if 0 <= i < nx and 0 <= j < ny:
            return float(self.rough[j, i])
        return 0.0

    def slip_scale_at(self, x_m: float, y_m: float) -> float:
        """Half-normal scale of the extra rough-ground wheel slip at a point (fraction)."""
        return self.rough_slip * self.rough_at(x_m, y_m)

    def attitude(self, pose: Pose2D) -> Attitude:
        """Pitch and roll of a P3-AT standing at `pose` with its four wheels on the ground.

        Pitch from the mean front and rear wheel heights over the wheelbase, roll from the
        mean left and right heights over the track (the body rocks about both diagonals).
        """
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        h = [
            self._height_one(pose.x_m + c * fx - s * ly, pose.y_m + s * fx + c * ly)
            for fx, ly in _WHEELS
        ]  # plain floats: the robot model asks at every physics step
        front, rear = 0.5 * (h[0] + h[1]), 0.5 * (h[2] + h[3])
        left, right = 0.5 * (h[0] + h[2]), 0.5 * (h[1] + h[3])
        return Attitude(
            pitch_rad=math.atan2(rear - front, WHEELBASE_M),
            roll_rad=math.atan2(left - right, WHEEL_TRACK_M),
            z_m=0.25 * (h[0] + h[1] + h[2] + h[3]),
        )

    def _height_one(self, x_m: float, y_m: float) -> float:
        """`height_at` of one point, in plain Python floats."""
        ny, nx = self.height.shape
        fx = min(max((x_m - self.origin[0]) / self.res_m - 0.5, 0.0), nx - 1.000001)
        fy = min(max((y_m - self.origin[1]) / self.res_m - 0.5, 0.0), ny - 1.000001)
        i, j = int(fx), int(fy)
        ax, ay = fx - i, fy - j
        h = self.height.item
        top = h(j, i) * (1 - ax) + h(j, i + 1) * ax
        bot = h(j + 1, i) * (1 - ax) + h(j + 1, i + 1) * ax
        return float(top * (1 - ay) + bot * ay)


def build_terrain(world: World, params: TerrainParams, *, seed: int = 0) -> Terrain | None:
    """The terrain of `world` (None when `params.amplitude` is 0: flat ground).

    Deterministic in the world's ground raster, `params` and `seed`.
    """
    a = params.amplitude
    if a == 0:
        return None
    rng = np.random.default_rng([int(seed), 0x7E77A])
    res = world.ground_res
    ny, nx = world.ground.shape
    ground = world.ground
    paved = (ground == SURFACE_CODE["path"]) | (ground == SURFACE_CODE["paving"])
    floor = ground == SURFACE_CODE["floor"]  # indoors: level with the paving, no bumps
    grass = ground == SURFACE_CODE["grass"]
    h = _smooth_noise(rng, (ny, nx), params.slope_wavelength_m / res) * params.slope_m
    h += (paved | floor) * np.float32(params.kerb_m)
    h += _bumps(rng, paved, res, params) * params.bump_m
    rough = np.zeros((ny, nx), np.float32)
    if params.rough_fraction > 0 and grass.any():
        patches = _smooth_noise(rng, (ny, nx), 6.0 / res)  # patches a few metres across
        thresh = float(np.quantile(patches[grass], 1.0 - params.rough_fraction))
        rough = (np.clip((patches - thresh) / 0.3 + 0.5, 0, 1) * grass).astype(np.float32)
    noise = rng.standard_normal((ny, nx)).astype(np.float32)
    fine = np.asarray(cv2.GaussianBlur(noise, (0, 0), 0.6), np.float32)
    fine /= np.float32(max(float(fine.std()), 1e-9))
    h += rough * fine * params.rough_m
    return Terrain(
        (h * a).astype(np.float32),
        rough,
        world.ground_origin,
        res,
        rough_slip=params.rough_slip * a,
    )


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cells: float) -> F32:
    """Zero-mean, unit-variance noise smooth over `cells` grid cells."""
    ny, nx = shape
    size = (max(2, math.ceil(ny / cells) + 2), max(2, math.ceil(nx / cells) + 2))
    coarse = rng.standard_normal(size)
    out = np.asarray(
        cv2.resize(coarse.astype(np.float32), (nx, ny), interpolation=cv2.INTER_CUBIC), np.float32
    )
    out -= out.mean()
    return np.asarray(out / max(float(out.std()), 1e-9), np.float32)


def _bumps(
    rng: np.random.Generator, paved: NDArray[np.bool_], res: float, params: TerrainParams
) -> F32:
    """Unit-height Gaussian bumps (sigma ~ 0.2 m) scattered over the paved cells."""
    cells = np.flatnonzero(paved)
    n = round(cells.size * res * res / 100.0 * params.bumps_per_100m2)
    spikes = np.zeros(paved.size, np.float32)
    if n and cells.size:
        spikes[rng.choice(cells, size=min(n, cells.size), replace=False)] = 1.0
    sigma = 0.2 / res
    out = cv2.GaussianBlur(spikes.reshape(paved.shape), (0, 0), sigma)
    return np.asarray(out * np.float32(2 * math.pi * sigma * sigma), np.float32)
