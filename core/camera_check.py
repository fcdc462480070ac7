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
    """

    commanded_deg: float
    measured_deg: float
    peak: float
    bearing_ok: bool
    scale: float
    scale_ok: bool

    def summary(self) -> str:
        """One sentence for the operator."""
        head = (
            f"turned {self.commanded_deg:+.1f} deg by odometry, the panorama shifted "
            f"{self.measured_deg:+.1f} deg (peak {self.peak:.2f})"
        )
        if not self.bearing_ok:
            return head + ": bearing_clockwise is WRONG (the shift has the opposite sign)"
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


def judge_turn(
    commanded_deg: float, measured_deg: float, peak: float, *, scale_tol: float = 0.1
) -> TurnCheck:
    """Compare a measured panorama shift with the commanded (odometry) turn.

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
    return TurnCheck(
        commanded_deg=float(commanded_deg),
        measured_deg=float(measured_deg),
        peak=float(peak),
        bearing_ok=(measured_deg > 0) == (commanded_deg > 0),
        scale=scale,
        scale_ok=abs(scale - 1.0) <= scale_tol,
    )


def corrected_model(model: CameraModel, check: TurnCheck) -> CameraModel:
    """The camera model with `bearing_clockwise` flipped if the check says it is wrong."""
    if check.bearing_ok:
        return model
    return replace(model, bearing_clockwise=not model.bearing_clockwise)
