"""Catadioptric camera model and precomputed unwarp (remap) tables.

The camera file (TOML, DESIGN section 2; the shell reads it with
`server.formats.read_camera_model`, `CameraModel.from_dict` takes its mapping)::

    [mirror]
    center_px = [322.0, 242.0]      # mirror centre in the raw image, x then y (px)
    radius_px = [62.0, 210.0]       # radii imaging elevation_deg[0] and elevation_deg[1]
    elevation_deg = [-50.0, 20.0]   # radius is linear in elevation in between
    forward_deg = 90.0              # raw-image angle (CCW from +x as displayed) looking ahead
    bearing_clockwise = true        # bearing grows clockwise in the raw image as displayed
    [unwarp]
    width_px = 360
    height_px = 70

Panorama geometry: column c of W looks at bearing b = (c + 0.5) * 360 / W - 180 deg
(clockwise from ahead); row r of H looks at elevation e = e_hi - (r + 0.5) * (e_hi - e_lo) / H
(row 0 highest). A bearing b appears in the raw image at angle a = forward - b (clockwise)
or a = forward + b, and at radius linear in e; raw pixel = (cx + rho cos a, cy - rho sin a).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray


def _pair(data: dict[str, Any], key: str, table: str) -> tuple[float, float]:
    value = data.get(key)
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise ValueError(f"[{table}] {key} must be a pair of numbers, got {value!r}")
    a, b = float(value[0]), float(value[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"[{table}] {key} must be finite, got {value!r}")
    return a, b


@dataclass(frozen=True, slots=True)
class CameraModel:
    """Mirror geometry in the raw image and the panorama size it unwarps to.

    Attributes
    ----------
    center_px : (x, y) mirror centre in the raw image (px).
    radius_px : radii (px) that image `elevation_deg[0]` and `elevation_deg[1]`.
    elevation_deg : (low, high) elevation range of the panorama (deg).
    forward_deg : raw-image angle (deg, CCW from +x as displayed) that looks straight ahead.
    bearing_clockwise : bearing grows clockwise in the raw image as displayed.
    width_px, height_px : panorama size (px); width covers 360 deg.
    """

    center_px: tuple[float, float] = (322.0, 242.0)
    radius_px: tuple[float, float] = (62.0, 210.0)
    elevation_deg: tuple[float, float] = (-50.0, 20.0)
    forward_deg: float = 90.0
    bearing_clockwise: bool = True
    width_px: int = 360
    height_px: int = 70

    def __post_init__(self) -> None:
        if self.radius_px[0] < 0 or self.radius_px[1] < 0 or self.radius_px[0] == self.radius_px[1]:
            raise ValueError(f"radius_px must be two distinct non-negative radii: {self.radius_px}")
        if not self.elevation_deg[0] < self.elevation_deg[1]:
            raise ValueError(f"elevation_deg must be (low, high), got {self.elevation_deg}")
        if not (isinstance(self.width_px, int) and self.width_px >= 8):
            raise ValueError(f"unwarp width_px must be an integer >= 8, got {self.width_px!r}")
        if not (isinstance(self.height_px, int) and self.height_px >= 3):
            raise ValueError(f"unwarp height_px must be an integer >= 3, got {self.height_px!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraModel:
        """Model from the camera-file mapping (`[mirror]` and `[unwarp]` tables)."""
        if not isinstance(data, dict) or not isinstance(data.get("mirror"), dict):
            raise ValueError("camera file needs a [mirror] table")
        mirror: dict[str, Any] = data["mirror"]
        unwarp: dict[str, Any] = data.get("unwarp", {})
        if not isinstance(unwarp, dict):
            raise ValueError("[unwarp] must be a table")
        unknown = sorted(set(mirror) - {
            "center_px", "radius_px", "elevation_deg", "forward_deg", "bearing_clockwise"})
        unknown += sorted(f"unwarp.{k}" for k in set(unwarp) - {"width_px", "height_px"})
        if unknown:
            raise ValueError(f"unknown camera-file key(s): {', '.join(unknown)}")
        forward = mirror.get("forward_deg", 90.0)
        clockwise = mirror.get("bearing_clockwise", True)
        if not isinstance(forward, int | float) or isinstance(forward, bool):
            raise ValueError(f"[mirror] forward_deg must be a number, got {forward!r}")
        if not isinstance(clockwise, bool):
            raise ValueError(f"[mirror] bearing_clockwise must be true/false, got {clockwise!r}")
        return cls(
            center_px=_pair(mirror, "center_px", "mirror"),
            radius_px=_pair(mirror, "radius_px", "mirror"),
            elevation_deg=_pair(mirror, "elevation_deg", "mirror"),
            forward_deg=float(forward),
            bearing_clockwise=clockwise,
            width_px=unwarp.get("width_px", 360),
            height_px=unwarp.get("height_px", 70),
        )

    def to_dict(self) -> dict[str, Any]:
        """The camera-file mapping (round-trips through `from_dict`)."""
        return {
            "mirror": {
                "center_px": list(self.center_px),
                "radius_px": list(self.radius_px),
                "elevation_deg": list(self.elevation_deg),
                "forward_deg": self.forward_deg,
                "bearing_clockwise": self.bearing_clockwise,
            },
            "unwarp": {"width_px": self.width_px, "height_px": self.height_px},
        }

    def bearings_deg(self) -> NDArray[np.float64]:
        """(W,) bearing of each panorama column (deg, clockwise from ahead)."""
        c = np.arange(self.width_px, dtype=np.float64)
        return (c + 0.5) * 360.0 / self.width_px - 180.0

    def elevations_deg(self) -> NDArray[np.float64]:
        """(H,) elevation of each panorama row (deg, row 0 highest)."""
        lo, hi = self.elevation_deg
        r = np.arange(self.height_px, dtype=np.float64)
        return hi - (r + 0.5) * (hi - lo) / self.height_px

    def raw_coordinates(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(H, W) raw-image x and y (px) sampled by each panorama pixel."""
        b = np.deg2rad(self.bearings_deg())
        e = self.elevations_deg()
        lo, hi = self.elevation_deg
        r0, r1 = self.radius_px
        rho = r0 + (e - lo) * (r1 - r0) / (hi - lo)
        sign = -1.0 if self.bearing_clockwise else 1.0
        a = math.radians(self.forward_deg) + sign * b
        x = self.center_px[0] + rho[:, None] * np.cos(a)[None, :]
        y = self.center_px[1] - rho[:, None] * np.sin(a)[None, :]
        return x.astype(np.float32), y.astype(np.float32)


@dataclass(frozen=True, slots=True, eq=False)
class UnwarpMap:
    """Precomputed `cv2.remap` tables for one camera model and one raw-frame shape.

    Attributes
    ----------
    model : the camera model.
    raw_shape : (height, width) of the raw frames the tables were built for (px).
    map1, map2 : fixed-point remap tables (`cv2.convertMaps` CV_16SC2 + CV_16UC1),
        relative to the crop `roi`.
    roi : (y0, y1, x0, x1) crop of the raw frame that contains every sampled pixel; only
        this crop is read, so colour conversion costs scale with the donut, not the frame.
    columns : None for the whole panorama, else the panorama columns this map produces
        (see `select_columns`).
    """

    model: CameraModel
    raw_shape: tuple[int, int]
    map1: NDArray[np.int16]
    map2: NDArray[np.uint16]
    roi: tuple[int, int, int, int]
    columns: NDArray[np.intp] | None = None

    @property
    def panorama_shape(self) -> tuple[int, int]:
        """(H, W) of the full panoramas of this camera model."""
        return self.model.height_px, self.model.width_px

    @property
    def output_shape(self) -> tuple[int, int]:
        """(H, W') of what `core.image.unwarp` returns with this map."""
        return int(self.map2.shape[0]), int(self.map2.shape[1])

    def select_rows(self, stop: int) -> UnwarpMap:
        """A map producing only the top `stop` rows of what this one produces (this map
        itself when that is every row)."""
        if not 1 <= stop <= self.output_shape[0]:
            raise ValueError(f"stop must be in [1, {self.output_shape[0]}], got {stop}")
        if stop == self.output_shape[0]:
            return self
        return UnwarpMap(
            model=self.model,
            raw_shape=self.raw_shape,
            map1=np.ascontiguousarray(self.map1[:stop]),
            map2=np.ascontiguousarray(self.map2[:stop]),
            roi=self.roi,
            columns=self.columns,
        )

    def select_columns(self, columns: NDArray[np.intp]) -> UnwarpMap:
        """A map producing only the given panorama columns (any order, may repeat)."""
        cols = np.asarray(columns, dtype=np.intp) % self.model.width_px
        return UnwarpMap(
            model=self.model,
            raw_shape=self.raw_shape,
            map1=np.ascontiguousarray(self.map1[:, cols]),
            map2=np.ascontiguousarray(self.map2[:, cols]),
            roi=self.roi,
            columns=cols,
        )


def build_unwarp_map(model: CameraModel, raw_shape: tuple[int, ...]) -> UnwarpMap:
    """Precompute the remap tables that unwarp raw frames of `raw_shape` (H, W[, C]).

    Samples outside the raw frame read as black (0).
    """
    if len(raw_shape) not in (2, 3) or raw_shape[0] < 2 or raw_shape[1] < 2:
        raise ValueError(f"raw_shape must be (height, width[, channels]), got {raw_shape!r}")
    h, w = int(raw_shape[0]), int(raw_shape[1])
    x, y = model.raw_coordinates()
    x0 = int(np.clip(math.floor(float(x.min())) - 1, 0, w - 1))
    x1 = int(np.clip(math.ceil(float(x.max())) + 2, x0 + 1, w))
    y0 = int(np.clip(math.floor(float(y.min())) - 1, 0, h - 1))
    y1 = int(np.clip(math.ceil(float(y.max())) + 2, y0 + 1, h))
    map1, map2 = cv2.convertMaps(x - x0, y - y0, cv2.CV_16SC2)
    return UnwarpMap(
        model=model,
        raw_shape=(h, w),
        map1=np.ascontiguousarray(map1),
        map2=np.ascontiguousarray(map2),
        roi=(y0, y1, x0, x1),
    )
