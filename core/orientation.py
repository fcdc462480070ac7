"""Relative-orientation Kalman filter (paper Section IV-F and Appendix A).

The state theta_delta (rad) is the robot's heading relative to the virtual reference
between references A (behind) and B (in front); P (rad^2) its variance. Symbols of the
paper inside the numerics: P state variance, R observation variance, S innovation
variance, W gain, V innovation, u the position between A and B.

Prediction (Eq. 10-14): theta += d_theta_msur - d_theta_ref, P += alpha (|d_R| + |d_L|) / W^2.
Observation (Eq. 7): (1 - u) theta_A + u theta_B, gated at chi-square(1) 95 % = 3.84.
Modified filter (Appendix A): A and B are gated independently with their likelihoods
scaled by 1 / (1 - u) and 1 / u; both pass -> one interpolated update; one passes -> the
weighted update of that reference alone. The observation variance is the parabola-based
Eq. 15 (capped) per reference, R = (1 - u) R_A + u R_B for the interpolated update (the
Appendix's fixed R_alpha is replaced by it; with R_A = R_B the two agree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.params import OrientationParams


@dataclass(frozen=True, slots=True)
class OrientationEstimate:
    """theta_delta (rad, CCW positive: current heading minus route heading) and variance."""

    theta_rad: float
    var_rad2: float


@dataclass(frozen=True, slots=True)
class Observation:
    """One reference's relative-orientation observation (NaN theta = no peak found)."""

    theta_rad: float
    var_rad2: float

    @property
    def valid(self) -> bool:
        return math.isfinite(self.theta_rad) and math.isfinite(self.var_rad2) and (
            self.var_rad2 > 0
        )


NO_OBSERVATION = Observation(math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class UpdateResult:
    """Outcome of an observation update.

    Attributes
    ----------
    estimate : the posterior.
    gate_a, gate_b : reference A / B passed its validation gate.
    e2_a, e2_b : their normalised squared innovations (NaN if not observed).
    applied : the state changed (at least one reference accepted with non-zero weight).
    """

    estimate: OrientationEstimate
    gate_a: bool
    gate_b: bool
    e2_a: float
    e2_b: float
    applied: bool


def odometry_variance(left_m: float, right_m: float, params: OrientationParams) -> float:
    """Eq. 12-14: Var(d_theta) = alpha (|d_R| + |d_L|) / W^2 (rad^2)."""
    return params.alpha_m * (abs(right_m) + abs(left_m)) / params.track_m**2


def predict(
    estimate: OrientationEstimate,
    dtheta_msur_rad: float,
    dtheta_ref_rad: float,
    left_m: float,
    right_m: float,
    params: OrientationParams,
) -> OrientationEstimate:
    """Eq. 10: theta += d_theta measured now - d_theta taught over the same distance."""
    values = (dtheta_msur_rad, dtheta_ref_rad, left_m, right_m)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"odometry for the orientation prediction must be finite: {values}")
    return OrientationEstimate(
        estimate.theta_rad + dtheta_msur_rad - dtheta_ref_rad,
        estimate.var_rad2 + odometry_variance(left_m, right_m, params),
    )


def update(
    estimate: OrientationEstimate,
    obs_a: Observation,
    obs_b: Observation,
    u: float,
    params: OrientationParams,
) -> UpdateResult:
    """Observation update from references A (weight 1 - u) and B (weight u).

    With `params.modified_filter` (Appendix A) A and B are gated independently; otherwise
    the interpolated observation is gated as a whole (Section IV-F). A missing observation
    fails its gate. The variance never grows.
    """
    if not 0.0 <= u <= 1.0 or not math.isfinite(u):
        raise ValueError(f"u must lie in [0, 1], got {u!r}")
    theta, p = estimate.theta_rad, estimate.var_rad2
    wa, wb = 1.0 - u, u
    va = obs_a.theta_rad - theta if obs_a.valid else math.nan
    vb = obs_b.theta_rad - theta if obs_b.valid else math.nan
    s_a = p + obs_a.var_rad2 if obs_a.valid else math.nan
    s_b = p + obs_b.var_rad2 if obs_b.valid else math.nan
    # Appendix A: e^2 = V^2 / (S / w) = w V^2 / S
    e2_a = wa * va * va / s_a if obs_a.valid else math.nan
    e2_b = wb * vb * vb / s_b if obs_b.valid else math.nan
    chi2 = params.gate_chi2

    if not params.modified_filter:
        # a reference with zero weight need not be observed
        ok_a, ok_b = obs_a.valid or wa == 0.0, obs_b.valid or wb == 0.0
        if not (ok_a and ok_b):
            return UpdateResult(estimate, False, False, e2_a, e2_b, False)
        r = (wa * obs_a.var_rad2 if wa else 0.0) + (wb * obs_b.var_rad2 if wb else 0.0)
        v = (wa * va if wa else 0.0) + (wb * vb if wb else 0.0)
        s = p + r
        passed = v * v / s < chi2
        if not passed:
            return UpdateResult(estimate, False, False, e2_a, e2_b, False)
        gain = p / s
        return UpdateResult(
            OrientationEstimate(theta + gain * v, p - gain * p), True, True, e2_a, e2_b, True
        )

    gate_a = obs_a.valid and e2_a < chi2
    gate_b = obs_b.valid and e2_b < chi2
    if gate_a and gate_b:
        r = wa * obs_a.var_rad2 + wb * obs_b.var_rad2
        s = p + r
        gain = p / s
        v = wa * va + wb * vb
        new = OrientationEstimate(theta + gain * v, p - gain * p)
        return UpdateResult(new, True, True, e2_a, e2_b, gain > 0)
    if gate_a:
        gain = wa * p / s_a  # W_A = P (S_A / (1 - u))^-1
        new = OrientationEstimate(theta + gain * va, p - gain * p)
        return UpdateResult(new, True, False, e2_a, e2_b, gain > 0)
    if gate_b:
        gain = wb * p / s_b  # W_B = P (S_B / u)^-1
        new = OrientationEstimate(theta + gain * vb, p - gain * p)
        return UpdateResult(new, False, True, e2_a, e2_b, gain > 0)
    return UpdateResult(estimate, False, False, e2_a, e2_b, False)
