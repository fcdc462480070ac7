"""Steering law (paper Eq. 16) with saturation and the speed schedule (Section IV-G).

omega = -kappa * theta_delta, clipped to +/- omega_max; forward speed v_straight on straight
sections and v_turn in sharp turns (0.60 / 0.45 m/s in the paper). The law is a rate, so it
does not depend on the frame rate. Saturation is ours (the paper's robot had its own limits).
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
    if command.v_mps <= 0:
        return command
    return Twist(command.v_mps, command.omega_radps + command.v_mps * turn_rate_radpm)
