"""The paper's convergence analysis (Section IV-B) as pure functions.

* `approximation_error_curve` - Fig. 6: reference A at (0, 0), B at (s, 0), the virtual
  reference at (u s, 0); features uniformly on a semicircle of radius r around A in the
  forward half-plane. The largest |theta_alpha - ((1 - u) theta_A + u theta_B)| (Eq. 4, 6)
  over the features, as a function of r.
* `simulate_point_features` - Figs. 7-8: a robot follows a straight route along +x with
  references every `ref_spacing_m`, seeing point features; its along-route position is its
  cumulative odometry (as in the paper); robot dynamics are not simulated (unicycle at
  constant speed). Method "zk" steers on the interpolated relative orientation
  (1 - u) theta_delta_A + u theta_delta_B (Eq. 7), "matsumoto" on the single nearest
  reference. The relative orientation against one reference is the mean over the features
  in that reference's forward 180 deg (Eq. 3) of (bearing from the reference - bearing
  from the robot), i.e. current heading minus reference heading for a pure rotation.
  omega = -kappa theta_delta (Eq. 16).
* `symmetric_features`, `asymmetric_features` - feature layouts like Figs. 7a and 8a.

Everything is in metres, radians and seconds; `_deg` outputs say so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def _wrap(a: F64) -> F64:
    out: F64 = (a + np.pi) % (2.0 * np.pi) - np.pi
    return out


def approximation_error_curve(
    radii_m: F64 | list[float],
    *,
    separation_m: float = 1.0,
    u: float = 0.5,
    n_features: int = 721,
    centre: Literal["a", "virtual"] = "a",
) -> F64:
    """Fig. 6: the largest interpolation error (deg) for features at each radius.

    Parameters
    ----------
    radii_m : radius of the feature semicircle (m), > 0.
    separation_m : distance between references A and B (m).
    u : position of the virtual reference between A (0) and B (1).
    n_features : features spread uniformly over the forward semicircle (-90..+90 deg).
    centre : "a" centres the semicircle on reference A (the paper's layout), "virtual" on
        the virtual reference (distance measured from the point the robot steers to).

    Notes
    -----
    Evaluated exactly, the paper's layout (centre "a", u = 0.5) gives 0.546 deg at
    r = 4 s and crosses 0.5 deg at r ~ 4.17 s; the paper states "below 0.5 deg at 4 times
    the separation". Measured from the virtual reference the error is 0.45 deg at 4 s.
    """
    r = np.asarray(radii_m, dtype=np.float64)
    if np.any(r <= 0) or not 0.0 <= u <= 1.0:
        raise ValueError("radii must be positive and u in [0, 1]")
    if centre not in ("a", "virtual"):
        raise ValueError(f"centre must be 'a' or 'virtual', got {centre!r}")
    phi = np.linspace(-0.5 * np.pi, 0.5 * np.pi, n_features)
    cx = 0.0 if centre == "a" else u * separation_m
    x = cx + r[:, None] * np.cos(phi)[None, :]
    y = r[:, None] * np.sin(phi)[None, :]
    theta_a = np.arctan2(y, x)
    theta_b = np.arctan2(y, x - separation_m)
    theta_v = np.arctan2(y, x - u * separation_m)
    # interpolate on the unwrapped angle (theta_b continues theta_a across +/-180 deg)
    theta_b = theta_a + _wrap(theta_b - theta_a)
    approx = (1.0 - u) * theta_a + u * theta_b
    err = np.abs(_wrap(theta_v - approx))
    out: F64 = np.degrees(err.max(axis=1))
    return out


def symmetric_features(
    *,
    length_m: float = 20.0,
    lateral_m: float = 6.0,
    spacing_m: float = 2.0,
    margin_m: float = 30.0,
) -> F64:
    """(K, 2) features in two rows at y = +/- lateral_m along the route (Fig. 7a-like)."""
    xs = np.arange(-margin_m, length_m + margin_m + 1e-9, spacing_m)
    left = np.stack([xs, np.full_like(xs, lateral_m)], axis=1)
    right = np.stack([xs, np.full_like(xs, -lateral_m)], axis=1)
    return np.concatenate([left, right])


def asymmetric_features(
    *,
    length_m: float = 20.0,
    lateral_m: float = 6.0,
    spacing_m: float = 2.0,
    margin_m: float = 30.0,
) -> F64:
    """(K, 2) features in one row on the left of the route only (Fig. 8a-like)."""
    xs = np.arange(-margin_m, length_m + margin_m + 1e-9, spacing_m)
    return np.stack([xs, np.full_like(xs, lateral_m)], axis=1)


@dataclass(frozen=True, slots=True, eq=False)
class Trajectory:
    """A simulated run: (T,) time (s), position (m), heading (rad), theta_delta (rad)."""

    method: str
    t_s: F64
    x_m: F64
    y_m: F64
    heading_rad: F64
    theta_delta_rad: F64

    def heading_away(self) -> F64:
        """(T,) rate of growth of |y| per metre travelled: sign(y) sin(heading)."""
        out: F64 = np.sign(self.y_m) * np.sin(self.heading_rad)
        return out


def relative_orientation(
    features: F64, ref_x_m: float, x_m: float, y_m: float, heading_rad: float
) -> float:
    """Mean over features in the reference's forward 180 deg of bearing(ref) - bearing(robot).

    Both bearings CCW from each pose's heading (the reference faces +x). For a robot that
    only rotated by d, the result is d (current heading - reference heading).
    """
    fx, fy = features[:, 0], features[:, 1]
    visible = fx > ref_x_m
    if not np.any(visible):
        return 0.0
    fx, fy = fx[visible], fy[visible]
    theta_ref = np.arctan2(fy, fx - ref_x_m)
    theta_robot = np.arctan2(fy - y_m, fx - x_m) - heading_rad
    return float(np.mean(_wrap(theta_ref - theta_robot)))


def simulate_point_features(
    features: F64,
    method: Literal["zk", "matsumoto"],
    *,
    length_m: float = 20.0,
    ref_spacing_m: float = 1.0,
    initial_offset_m: float = 0.5,
    speed_mps: float = 0.6,
    dt_s: float = 0.25,
    gain: float = 1.5,
) -> Trajectory:
    """Figs. 7-8: follow a straight route along +x from (0, initial_offset_m), heading 0.

    The along-route position is the distance travelled (cumulative odometry); references
    sit at x = 0, s, 2 s, ... up to `length_m`.
    """
    if method not in ("zk", "matsumoto"):
        raise ValueError(f"method must be 'zk' or 'matsumoto', got {method!r}")
    f = np.asarray(features, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] != 2 or f.shape[0] < 1:
        raise ValueError("features must be a (K, 2) array")
    n_refs = math.floor(length_m / ref_spacing_m + 1e-9) + 1
    steps = math.ceil(length_m / (speed_mps * dt_s))
    x, y, h, s = 0.0, float(initial_offset_m), 0.0, 0.0
    out = np.zeros((steps + 1, 5))
    for i in range(steps + 1):
        pos = s / ref_spacing_m
        if method == "zk":
            a = min(math.floor(pos), n_refs - 2)
            u = min(max(pos - a, 0.0), 1.0)
            ta = relative_orientation(f, a * ref_spacing_m, x, y, h)
            tb = relative_orientation(f, (a + 1) * ref_spacing_m, x, y, h)
            td = (1.0 - u) * ta + u * tb
        else:
            j = min(round(pos), n_refs - 1)
            td = relative_orientation(f, j * ref_spacing_m, x, y, h)
        out[i] = (i * dt_s, x, y, h, td)
        omega = -gain * td
        h += omega * dt_s
        x += speed_mps * dt_s * math.cos(h)
        y += speed_mps * dt_s * math.sin(h)
        s += speed_mps * dt_s
    return Trajectory(method, out[:, 0], out[:, 1], out[:, 2], out[:, 3], out[:, 4])
