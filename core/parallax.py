"""Rear-parallax steering term: the lateral offset seen as front-minus-rear ICC shift.

Ours, beyond the paper. The frontal ICC shift theta_F against a reference mixes the heading
error psi with the lateral offset x (paper Fig. 3: "lateral displacement error and
orientation error cannot be distinguished"): theta_F ~ psi - x / r_F for features at
distance r_F ahead. The rear 180 deg sees the same rotation but the opposite parallax,
theta_R ~ psi + x / r_R, so the difference p = theta_F - theta_R ~ -x (1 / r_F + 1 / r_R)
carries the lateral offset alone (against the same reference the rotation, and the
reference's own heading, cancel exactly). The steering law zeroes
theta_delta + gain * p instead of theta_delta: the lateral feedback, which with a frontal
template alone is as weak as the features ahead are far, is (1 + 2 gain) times stronger
when the features ahead and behind are alike, and the sign argument of the paper's
convergence proof is unchanged (both terms push towards the route).

The rear template is the same machinery as the frontal one on the panorama turned by half a
turn: `rear_image_params` gives its width, `rear_offset` the column offset (W // 2).

The rear template keeps only the upper rows (`rear_rows`): the ground just behind the robot
holds its own shadow when it drives towards the sun, a feature fixed to the robot.

Sharp turns: no parallax in a turn, and it restarts from 0 after one (a lateral offset
before a 90 deg corner is an along-route offset after it), measured again only
`resume_after_turn_m` past the turn (`straight_after`, `measuring`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from core.params import ImageParams, ParallaxParams


def rear_offset(width: int) -> int:
    """Column offset (px) that turns the frontal geometry into the rear one: W // 2."""
    return width // 2


def rear_image_params(image: ImageParams, rear_fov_deg: float) -> ImageParams:
    """Image parameters of the rear template: the frontal ones with the rear width (deg) and
    every row (the rear keeps its own, `rear_rows`)."""
    if rear_fov_deg <= 0:
        raise ValueError("rear_fov_deg is 0: no rear template")
    return replace(image, template_fov_deg=float(rear_fov_deg), template_rows=0)


def rear_rows(height: int, params: ParallaxParams) -> slice:
    """Panorama rows the rear template uses: the top `params.rear_rows` (all when 0)."""
    n = params.rear_rows
    return slice(0, height if n == 0 else min(n, height))


def straight_after(straight_m: float, sharp_turn: bool, travel_m: float) -> float:
    """Distance travelled since the last sharp turn after one step (m): 0 in a turn."""
    if sharp_turn:
        return 0.0
    return straight_m + abs(travel_m) if math.isfinite(travel_m) else straight_m


def measuring(straight_m: float, params: ParallaxParams) -> bool:
    """Whether the parallax is measured this far past the last sharp turn (m)."""
    return straight_m >= params.resume_after_turn_m


def smooth(
    previous_rad: float,
    observations: Sequence[tuple[float, float]],
    travel_m: float,
    params: ParallaxParams,
) -> float:
    """Smoothed parallax after one step (rad).

    Parameters
    ----------
    previous_rad : the smoothed value before the step (rad).
    observations : (p_rad, weight) pairs, e.g. against references A and B with weights
        1 - u and u; a p that is not finite or lies further than `gate_deg` from
        `previous_rad` is dropped.
    travel_m : distance travelled in the step (m); the smoothing is exponential in it.
    """
    gate = math.radians(params.gate_deg)
    total = 0.0
    acc = 0.0
    for value, weight in observations:
        if math.isfinite(value) and weight > 0 and abs(value - previous_rad) <= gate:
            total += weight
            acc += weight * value
    if total <= 0.0 or not math.isfinite(travel_m):
        return previous_rad
    rate = 1.0 - math.exp(-abs(travel_m) / params.smoothing_m)
    return previous_rad + rate * (acc / total - previous_rad)


def steering_angle(theta_delta_rad: float, parallax_rad: float, params: ParallaxParams) -> float:
    """The angle the steering law zeroes: theta_delta + gain * clip(parallax) (rad)."""
    limit = math.radians(params.max_deg)
    return theta_delta_rad + params.gain * min(max(parallax_rad, -limit), limit)
