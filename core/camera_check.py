"""Bearing self-check of a camera file: a turn on the spot is a pure azimuth shift.

Turning the robot on the spot by a known angle (odometry) rolls the panorama by that
angle. The full 360 deg image cross-correlation (patch-normalised panoramas, one FFT per
row) measures the roll: `measured_deg` follows DESIGN section 2 (current heading -
reference heading, counter-clockwise positive; a panorama rolled by +k columns is a shift
of +k * 360 / W). With the right `bearing_clockwise` the measured shift has the sign of the
commanded turn; with the wrong one it has the opposite sign. The ratio measured /
commanded is the azimuth scale: about 1 when the centre is right; a centre far off, or a
camera far from the turning axis, shows as a ratio away from 1 and a low peak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from core.camera import CameraModel
from core.image import normalise_patches
from core.params import ImageParams


@dataclass(frozen=True, slots=True)
class TurnCheck:
    """The verdict of one turn.

    Attributes
    ----------
    commanded_deg : odometry heading change (deg, CCW positive).
    measured_deg : panorama shift (deg, same convention).
    peak : normalised correlation at the measured shift (1 = identical panoramas).
    bearing_ok : the measured shift has the commanded sign.
    scale : |measured / commanded| (azimuth scale; 1 is right).
    scale_ok : `scale` within `scale_tol` of 1.
    centre_error_px : estimated (x, y) of the model's centre minus the true one (px), from
        how the shift varies with the bearing (`centre_error_px`); None if not judged.
    centre_ok : the estimated centre error is within `centre_tol_px` (None: not judged).
    """

    commanded_deg: float
    measured_deg: float
    peak: float
    bearing_ok: bool
    scale: float
    scale_ok: bool
    centre_error_px: tuple[float, float] | None = None
    centre_ok: bool | None = None

    def summary(self) -> str:
        """One sentence for the operator."""
        head = (
            f"turned {self.commanded_deg:+.1f} deg by odometry, the panorama shifted "
            f"{self.measured_deg:+.1f} deg (peak {self.peak:.2f})"
        )
        if not self.bearing_ok:
            return head + ": bearing_clockwise is WRONG (the shift has the opposite sign)"
        if self.centre_ok is False and self.centre_error_px is not None:
            ex, ey = self.centre_error_px
            return head + (
                f": bearing_clockwise is right, but the shift varies with the bearing: the "
                f"mirror centre looks ({ex:+.1f}, {ey:+.1f}) px off (or the robot slipped)"
            )
        if not self.scale_ok:
            return head + (
                f": the sign is right but the azimuth scale is {self.scale:.2f} (check the "
                "mirror centre, and that the camera sits on the turning axis)"
            )
        return head + f": bearing_clockwise is right and the azimuth scale is {self.scale:.2f}"


def rotation_shift_deg(
    before: NDArray[np.uint8], after: NDArray[np.uint8], params: ImageParams | None = None
) -> tuple[float, float]:
    """Circular azimuth shift of `after` against `before`: (shift_deg, peak).

    Both are (H, W) uint8 panoramas covering 360 deg. `shift_deg` is in (-180, 180],
    sub-degree (parabola through the peak); `peak` is the normalised correlation there.
    """
    if before.shape != after.shape or before.ndim != 2:
        raise ValueError(f"panoramas must be equal (H, W) arrays: {before.shape}, {after.shape}")
    p = params if params is not None else ImageParams()
    a = normalise_patches(before, p).astype(np.float64)
    b = normalise_patches(after, p).astype(np.float64)
    w = a.shape[1]
    spec = np.conj(np.fft.rfft(a, axis=1)) * np.fft.rfft(b, axis=1)
    curve = np.fft.irfft(spec.sum(axis=0), n=w)
    energy = math.sqrt(float(np.sum(a * a)) * float(np.sum(b * b)))
    curve = curve / energy if energy > 0 else curve
    k = int(np.argmax(curve))
    y0, y1, y2 = curve[(k - 1) % w], curve[k], curve[(k + 1) % w]
    den = y0 - 2 * y1 + y2
    off = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    lag = k + max(-0.5, min(0.5, off))
    if lag > w / 2:
        lag -= w
    return float(lag * 360.0 / w), float(y1)


def sector_shifts_deg(
    before: NDArray[np.uint8],
    after: NDArray[np.uint8],
    around_deg: float,
    *,
    sectors: int = 8,
    window_deg: float = 10.0,
    params: ImageParams | None = None,
) -> NDArray[np.float64]:
    """(sectors,) local shifts (deg) of equal azimuth sectors of `before` in `after`,
    searched within `window_deg` of `around_deg` (the whole-panorama shift).

    A turn on the spot shifts every bearing alike; with the mirror centre off, the shift
    varies with the bearing (roughly as a sinusoid), so the spread of these shifts shows a
    wrong centre.
    """
    p = params if params is not None else ImageParams()
    a = normalise_patches(before, p).astype(np.float64)
    b = normalise_patches(after, p).astype(np.float64)
    w = a.shape[1]
    lags = np.arange(
        math.floor((around_deg - window_deg) * w / 360.0),
        math.ceil((around_deg + window_deg) * w / 360.0) + 1,
    )
    out = np.empty(sectors)
    cols = np.arange(w)
    for k in range(sectors):
        sel = cols[k * w // sectors : (k + 1) * w // sectors]
        tpl = a[:, sel]
        scores = np.array([float(np.sum(tpl * b[:, (sel + lag) % w])) for lag in lags])
        i = int(np.argmax(scores))
        off = 0.0
        if 0 < i < len(scores) - 1:
            y0, y1, y2 = scores[i - 1], scores[i], scores[i + 1]
            den = y0 - 2 * y1 + y2
            off = 0.5 * (y0 - y2) / den if den < 0 else 0.0
        out[k] = (lags[i] + off) * 360.0 / w
    return out


def centre_error_px(
    shifts_deg: NDArray[np.float64], turn_deg: float, model: CameraModel
) -> tuple[float, float]:
    """Estimated (ex, ey) = model centre - true centre (px) from `sector_shifts_deg`.

    With the centre off by e, a raw-image direction at angle a (about the true centre, at
    radius rho) is seen at a + (ex sin a + ey cos a) / rho; a turn by theta then shifts a
    sector at bearing b by theta + 2 sin(theta/2) |e| / rho cos(a + psi + s theta/2),
    a = forward + s b (s = -1 for bearings clockwise), psi the image angle of e (y down).
    A least-squares sinusoid through the sector shifts gives |e| and psi; rho is the
    harmonic mean radius of the annulus. Valid for a right bearing sign and small errors.
    """
    n = len(shifts_deg)
    b = np.radians((np.arange(n) + 0.5) * 360.0 / n - 180.0)
    design = np.stack([np.ones(n), np.cos(b), np.sin(b)], axis=1)
    _, ca, cb = np.linalg.lstsq(design, np.asarray(shifts_deg, np.float64), rcond=None)[0]
    amp = math.radians(math.hypot(ca, cb))
    phi = math.atan2(cb, ca)
    theta = math.radians(turn_deg)
    f = math.radians(model.forward_deg)
    psi = (phi - f + theta / 2) if model.bearing_clockwise else (-phi - f - theta / 2)
    r0, r1 = sorted(model.radius_px)
    rho = (r1 - r0) / math.log(r1 / r0) if r0 > 0 and r1 > r0 else max(r1, 1.0)
    half = 2.0 * math.sin(theta / 2)  # signed: a turn the other way flips the sinusoid
    size = amp * rho / (half if abs(half) > 1e-6 else 1e-6)
    return size * math.cos(psi), size * math.sin(psi)


def judge_turn(
    commanded_deg: float,
    measured_deg: float,
    peak: float,
    *,
    scale_tol: float = 0.1,
    centre_error: tuple[float, float] | None = None,
    centre_tol_px: float = 3.0,
) -> TurnCheck:
    """Compare a measured panorama shift with the commanded (odometry) turn.

    `centre_error` (from `centre_error_px`) is judged only when the bearing sign is right.
    The estimate is coarse (+/-1.5 px on the simulator, where the mirror wobbles, and
    worse when the robot slips sideways while it turns): `centre_tol_px` is 3 px; the fit
    is the accurate way to the centre, this only hints at a centre far off.

    Raises
    ------
    ValueError
        If the turn is too small to judge (|commanded| < 5 deg) or not finite.
    """
    if not (math.isfinite(commanded_deg) and math.isfinite(measured_deg)):
        raise ValueError("the turn and the shift must be finite")
    if abs(commanded_deg) < 5.0:
        raise ValueError(f"the robot turned only {commanded_deg:+.1f} deg; at least 5 are needed")
    scale = abs(measured_deg / commanded_deg)
    bearing_ok = (measured_deg > 0) == (commanded_deg > 0)
    error = centre_error if bearing_ok else None
    return TurnCheck(
        commanded_deg=float(commanded_deg),
        measured_deg=float(measured_deg),
        peak=float(peak),
        bearing_ok=bearing_ok,
        scale=scale,
        scale_ok=abs(scale - 1.0) <= scale_tol,
        centre_error_px=None if error is None else (float(error[0]), float(error[1])),
        centre_ok=None if error is None else math.hypot(*error) <= centre_tol_px,
    )


def corrected_model(model: CameraModel, check: TurnCheck) -> CameraModel:
    """The camera model with `bearing_clockwise` flipped if the check says it is wrong."""
    if check.bearing_ok:
        return model
    return replace(model, bearing_clockwise=not model.bearing_clockwise)


def suggested_center_px(model: CameraModel, check: TurnCheck) -> tuple[float, float] | None:
    """The centre moved by the estimated error when the check found it off, else None.

    Only a hint: a robot that also translates while it turns (wheel slip), or a camera
    far from the turning axis, makes the shift vary with the bearing too (parallax).
    """
    if check.centre_ok is not False or check.centre_error_px is None:
        return None
    ex, ey = check.centre_error_px
    return round(model.center_px[0] - ex, 2), round(model.center_px[1] - ey, 2)
