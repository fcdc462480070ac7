"""Camera optics and sensor defects of the simulated camera: exposure and white-balance
drift, lens flare when the sun is in view, water drops and dirt on the mirror.

* Drift: the camera's auto-exposure and auto-white-balance wander slowly. Each is a seeded
  sum of three sines with periods of 17-73 s, unit peak: the shown gain is multiplied by
  ``2 ** (exposure_drift_stops * s(t))``, the blue and red channels by
  ``1 + white_balance_drift * s_c(t)``.
* Flare: when the sun's disc is in the mirror's field of view and not hidden (its pixels in
  the rendered panorama), the optics veil the frame (a uniform lift) and ghosts of the sun
  line up with the mirror centre on the raw frame, as internal reflections of a
  catadioptric lens do. Both scale with `lens_flare` and the visible fraction of the disc.
* Mirror defects: water drops (discs of 3-10 px that blur what lies behind them and dim it
  a little) and dirt (soft spots that dim and haze, and a thin film that dims the whole
  view), fixed on the mirror, so fixed in the raw frame; seeded. Only the patches they cover
  are processed.

All parameters 0 -> nothing is touched (the frame stays bit-identical).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from core.camera import CameraModel
from server.sim.validation import require_non_negative

F32 = NDArray[np.float32]
U8 = NDArray[np.uint8]

DRIFT_PERIODS_S = (73.0, 31.0, 17.0)
DRIFT_WEIGHTS = (0.55, 0.3, 0.15)
#: ghosts along the sun -> mirror-centre line: (position factor, radius px, peak DN, BGR tint)
GHOSTS: tuple[tuple[float, float, float, tuple[float, float, float]], ...] = (
    (0.55, 10.0, 40.0, (1.0, 0.8, 0.5)),
    (-0.35, 18.0, 26.0, (0.6, 1.0, 0.7)),
    (-0.8, 30.0, 16.0, (1.0, 0.6, 1.0)),
)
VEIL_DN = 14.0
FILM = 0.05  # light a filthy mirror's film takes from the whole view (fraction)
BLUR_PX = 4  # half-width of the blur behind drops and dirt (px)


@dataclass(frozen=True, eq=False)
class _Spot:
    """A patch of mirror defects: `box` (y0, y1, x0, x1) in the crop, `blur` (h, w) float32
    weight of the blurred view, `dim` (h, w, 3) uint8 transmission in 255ths."""

    box: tuple[int, int, int, int]
    blur: F32
    dim: U8


@dataclass(frozen=True, slots=True)
class OpticsEffects:
    """Optics parameters (0 = off).

    Attributes
    ----------
    exposure_drift_stops : peak exposure drift (stops).
    white_balance_drift : peak fractional drift of the blue and red gains.
    lens_flare : flare strength (1 = a strong flare: veil 14 DN, brightest ghost 40 DN).
    mirror_drops : number of water drops on the mirror.
    mirror_dirt : dirt on the mirror, 0 (clean) .. 1 (filthy): spot count and opacity.
    """

    exposure_drift_stops: float = 0.0
    white_balance_drift: float = 0.0
    lens_flare: float = 0.0
    mirror_drops: int = 0
    mirror_dirt: float = 0.0

    def __post_init__(self) -> None:
        require_non_negative(self)
        if self.white_balance_drift >= 1 or self.mirror_dirt > 1:
            raise ValueError("white_balance_drift must be < 1 and mirror_dirt <= 1")


def drift(t_s: float, seed: int, channel: int) -> float:
    """A slow seeded wander in [-1, 1] at time `t_s` (s); `channel` picks an independent one."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0xD21F7, channel])
    ph = rng.uniform(0, 2 * math.pi, len(DRIFT_PERIODS_S))
    return float(
        sum(
            w * math.sin(2 * math.pi * t_s / p + f)
            for w, p, f in zip(DRIFT_WEIGHTS, DRIFT_PERIODS_S, ph, strict=True)
        )
    )


class Optics:
    """Applies `OpticsEffects` to raw-frame crops (see the module docstring).

    Parameters
    ----------
    effects : the parameters.
    camera_model : the mirror model (sun position, the donut ring).
    roi : (y0, y1, x0, x1) of the raw frame the crops cover (px).
    seed : drift phases and mirror-defect layout.
    """

    def __init__(
        self,
        effects: OpticsEffects,
        camera_model: CameraModel,
        roi: tuple[int, int, int, int],
        *,
        seed: int = 0,
    ) -> None:
        self.effects = effects
        self.model = camera_model
        self.roi = roi
        self.seed = seed
        self._defects = _mirror_defects(effects, camera_model, roi, seed)
        y0, y1, x0, x1 = roi
        self._mirror = np.zeros((y1 - y0, x1 - x0), np.uint8)  # the veil falls on the mirror
        centre = (round(camera_model.center_px[0] - x0), round(camera_model.center_px[1] - y0))
        cv2.circle(self._mirror, centre, round(max(camera_model.radius_px)), 255, -1)

    def exposure_factor(self, t_s: float) -> float:
        """Multiplier of the shown gain at `t_s`: the drift and a dirty mirror's film (1
        without either)."""
        a = self.effects.exposure_drift_stops
        film = 1.0 - FILM * self.effects.mirror_dirt  # a dirty mirror's film dims it all
        return film if not a else film * float(2.0 ** (a * drift(t_s, self.seed, 0)))

    def white_balance(self, t_s: float) -> tuple[float, float, float] | None:
        """(B, G, R) channel gains at `t_s`, None without drift."""
        a = self.effects.white_balance_drift
        if not a:
            return None
        return (1.0 + a * drift(t_s, self.seed, 1), 1.0, 1.0 + a * drift(t_s, self.seed, 2))

    def sun_raw_px(self, bearing_deg: float, elevation_deg: float) -> tuple[float, float] | None:
        """Raw-frame (x, y) of a direction, None outside the mirror's elevation range."""
        m = self.model
        lo, hi = m.elevation_deg
        if not lo <= elevation_deg <= hi:
            return None
        r0, r1 = m.radius_px
        rho = r0 + (elevation_deg - lo) * (r1 - r0) / (hi - lo)
        sign = 1.0 if m.bearing_clockwise else -1.0
        a = math.radians(m.forward_deg - sign * bearing_deg)
        return m.center_px[0] + rho * math.cos(a), m.center_px[1] - rho * math.sin(a)

    def apply(self, roi: U8, sun_px: tuple[float, float] | None, sun_visible: float) -> U8:
        """The crop with mirror defects, then flare from a sun at raw `sun_px` of which the
        fraction `sun_visible` shows (`roi` itself when nothing applies)."""
        out = roi
        if self._defects:
            out = roi.copy()
            h, w = out.shape[:2]
            for spot in self._defects:
                ya, yb, xa, xb = spot.box
                # blur with the neighbours around the box, then blend and dim inside it
                pa, pb = max(0, ya - BLUR_PX), min(h, yb + BLUR_PX)
                qa, qb = max(0, xa - BLUR_PX), min(w, xb + BLUR_PX)
                near = cv2.blur(roi[pa:pb, qa:qb], (2 * BLUR_PX + 1, 2 * BLUR_PX + 1))
                blurred = near[ya - pa : yb - pa, xa - qa : xb - qa]
                sub = cv2.blendLinear(roi[ya:yb, xa:xb], blurred, 1.0 - spot.blur, spot.blur)
                out[ya:yb, xa:xb] = cv2.multiply(sub, spot.dim, scale=1.0 / 255.0)
        k = self.effects.lens_flare * sun_visible
        if k > 0 and sun_px is not None:
            out = self._flare(out, sun_px, k)
        return np.asarray(out, np.uint8)

    def _flare(self, roi: U8, sun_px: tuple[float, float], k: float) -> U8:
        y0, _y1, x0, _x1 = self.roi
        cx, cy = self.model.center_px
        sx, sy = sun_px
        out = roi.copy()
        cv2.add(roi, (k * VEIL_DN,) * 3 + (0.0,), dst=out, mask=self._mirror)
        h, w = out.shape[:2]
        for f, radius, peak, tint in GHOSTS:
            gx, gy = cx + f * (sx - cx) - x0, cy + f * (sy - cy) - y0
            r = math.ceil(radius)
            xa, xb = max(0, int(gx) - r), min(w, int(gx) + r + 1)
            ya, yb = max(0, int(gy) - r), min(h, int(gy) + r + 1)
            if xa >= xb or ya >= yb:
                continue
            yy, xx = np.mgrid[ya:yb, xa:xb].astype(np.float32)
            d2 = ((xx - gx) ** 2 + (yy - gy) ** 2) / np.float32(radius * radius)
            prof = np.clip(1.0 - d2, 0, 1) ** 0.5 * np.float32(k * peak)
            patch = (prof[..., None] * np.asarray(tint, np.float32)).astype(np.uint8)
            out[ya:yb, xa:xb] = cv2.add(out[ya:yb, xa:xb], patch)
        return np.asarray(out, np.uint8)


def _mirror_defects(
    effects: OpticsEffects, model: CameraModel, roi: tuple[int, int, int, int], seed: int
) -> list[_Spot]:
    """The mirror's defects over the crop, one `_Spot` per connected patch (none without
    drops or dirt)."""
    n_drops, dirt = effects.mirror_drops, effects.mirror_dirt
    if not n_drops and not dirt:
        return []
    y0, y1, x0, x1 = roi
    h, w = y1 - y0, x1 - x0
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0xD207])
    cx, cy = model.center_px[0] - x0, model.center_px[1] - y0
    r0, r1 = sorted(model.radius_px)
    blur_a = np.zeros((h, w), np.float32)
    dim = np.zeros((h, w), np.float32)

    def spots(n: int, rmin: float, rmax: float) -> list[tuple[int, int, int]]:
        out = []
        for _ in range(n):
            rho = math.sqrt(rng.uniform(r0 * r0, r1 * r1))
            ang = rng.uniform(0, 2 * math.pi)
            rad = rng.uniform(rmin, rmax)
            x, y = cx + rho * math.cos(ang), cy + rho * math.sin(ang)
            out.append((round(x), round(y), round(rad)))
        return out

    for x, y, r in spots(n_drops, 3.0, 10.0):
        cv2.circle(blur_a, (x, y), r, 0.9, -1, cv2.LINE_AA)
        cv2.circle(dim, (x, y), r, 0.1, -1, cv2.LINE_AA)
    for x, y, r in spots(round(60 * dirt), 2.0, 9.0):
        cv2.circle(dim, (x, y), r, 0.5 * dirt, -1, cv2.LINE_AA)
        cv2.circle(blur_a, (x, y), r + 2, 0.4 * dirt, -1, cv2.LINE_AA)
    blur_a = np.clip(cv2.GaussianBlur(blur_a, (0, 0), 1.5), 0, 1).astype(np.float32)
    dim = np.asarray(cv2.GaussianBlur(dim, (0, 0), 2.0), np.float32)
    dim_u8 = np.clip((1.0 - dim) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    touched = ((blur_a > 1e-3) | (dim_u8 < 255)).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(touched, connectivity=8)
    out = []
    for k in range(1, count):
        x, y, bw, bh = (int(v) for v in stats[k, :4])
        mine = labels[y : y + bh, x : x + bw] == k
        patch_dim = np.where(mine, dim_u8[y : y + bh, x : x + bw], 255).astype(np.uint8)
        out.append(
            _Spot(
                (y, y + bh, x, x + bw),
                np.where(mine, blur_a[y : y + bh, x : x + bw], 0).astype(np.float32),
                np.asarray(cv2.merge([patch_dim] * 3), np.uint8),
            )
        )
    return out
