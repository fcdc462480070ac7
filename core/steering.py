"""Steering law (paper Eq. 16) with saturation and the speed schedule (Section IV-G).

omega = -kappa * theta_delta, clipped to +/- omega_max; forward speed v_straight on straight
sections and v_turn in sharp turns (0.60 / 0.45 m/s in the paper). The law is a rate, so it
does not depend on the frame rate. Saturation is ours (the paper's robot had its own limits).

Integral action (ours, beyond Eq. 16): `integrate_bias` accumulates a curvature bias c
(rad/m) that is added to the command as omega += v * c (`add_curvature`), so a constant
curvature disturbance (a slipping wheel, a wrong wheel radius) is cancelled without a
steady steering angle, hence without a steady lateral offset. It is a curvature, not a
turn rate, because those disturbances scale with the distance the wheels roll.
"""

from __future__ import annotations

import math

from core.params import SteeringParams
from core.types import Twist


def steering_command(
    theta_delta_rad: float,
    sharp_turn: bool,
    params: SteeringParams,
    *,
    speed_limit_mps: float | None = None,
) -> Twist:
    """Velocity command that drives the relative orientation theta_delta to zero.

    Parameters
    ----------
    theta_delta_rad : relative orientation (rad, CCW positive).
    sharp_turn : the robot is in a sharp turn (use the turn speed).
    params : steering parameters.
    speed_limit_mps : optional extra cap on the forward speed (m/s, >= 0).

    Raises
    ------
    ValueError : theta_delta_rad or speed_limit_mps is not finite (never a NaN command).
    """
    if not math.isfinite(theta_delta_rad):
        raise ValueError(f"theta_delta_rad must be finite, got {theta_delta_rad!r}")
    limit = params.omega_max_radps
    omega = min(max(-params.gain * theta_delta_rad, -limit), limit)
    v = params.v_turn_mps if sharp_turn else params.v_straight_mps
    if speed_limit_mps is not None:
        if not (math.isfinite(speed_limit_mps) and speed_limit_mps >= 0):
            raise ValueError(f"speed_limit_mps must be finite and >= 0, got {speed_limit_mps!r}")
        v = min(v, speed_limit_mps)
    return Twist(float(v), float(omega) + 0.0)


def turn_feedforward(command: Twist, turn_rate_radpm: float) -> Twist:
    """`command` plus the taught turn rate: omega + v * dtheta_ref/dd (rad/s).

    Ours, beyond Eq. 16: a proportional law alone lags a turn by omega_ref / kappa (17 deg
    in a 1 m radius turn at 0.45 m/s), which leaves the robot ~30 cm outside the taught
    path after a 90 deg corner. Apply it to the speed actually sent (after any schedule);
    a command that does not move forward gets none.
    """
    if not math.isfinite(turn_rate_radpm):
        raise ValueError(f"turn_rate_radpm must be finite, got {turn_rate_radpm!r}")
    return add_curvature(command, turn_rate_radpm)


def add_curvature(command: Twist, curvature_radpm: float) -> Twist:
    """`command` plus a curvature: omega + v * curvature (rad/s).

    Apply it to the speed actually sent (after any schedule); a command that does not move
    forward gets none.
    """
    if not math.isfinite(curvature_radpm):
        raise ValueError(f"curvature_radpm must be finite, got {curvature_radpm!r}")
    if command.v_mps <= 0:
        return command
    return Twist(command.v_mps, command.omega_radps + command.v_mps * curvature_radpm)


def integrate_bias(
    bias_radpm: float, steer_rad: float, travel_m: float, params: SteeringParams
) -> float:
    """The curvature bias after one step of travel (rad/m).

    c <- clip(c - (kappa / v_straight) * steer * |travel| / integral_m, +/- integral_max):
    at the straight speed the bias takes over a steady proportional demand
    -kappa * steer after `integral_m` of travel (a PI law with that reset distance). It is
    held (anti-windup) when |steer| is outside the band (a start offset, a turn exit) or
    the proportional command saturates; the caller holds it in sharp turns and while
    stopped. `integral_m = 0` keeps it at 0.

    Parameters
    ----------
    bias_radpm : the bias before the step (rad/m).
    steer_rad : the angle the steering law zeroes this step (rad, CCW positive).
    travel_m : distance travelled in the step (m).
    params : steering parameters.
    """
    if params.integral_m <= 0:
        return 0.0
    if not (math.isfinite(steer_rad) and math.isfinite(travel_m)):
        return bias_radpm
    if abs(steer_rad) > math.radians(params.integral_band_deg):
        return bias_radpm
    if params.gain * abs(steer_rad) >= params.omega_max_radps:
        return bias_radpm
    demand = -params.gain * steer_rad / params.v_straight_mps
    bias = bias_radpm + demand * abs(travel_m) / params.integral_m
    limit = params.integral_max_radpm
    return min(max(bias, -limit), limit)
