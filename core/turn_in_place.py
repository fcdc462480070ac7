"""Turning on the spot by a set angle on odometry, before a run sets off.

A run that finds the robot facing away from the way it is to follow (turned more than
~30 deg from the route's direction, or facing back along it for a run in the other
direction) turns on the spot first. Not in the paper, whose repeat starts facing along the
route. The turn is closed on the wheel odometry's heading: it accumulates the heading's
increments (so a half turn across +-pi is counted right), commands omega = gain x the angle
left, limited to [omega_min, omega_max] in magnitude (a skid-steer robot does not start to
turn at a very low rate), and is done within `tolerance_deg`. The orientation filter then
starts from the measured heading plus the angle turned, and the ICC corrects what the
odometry got wrong. Pure: `TurnState` in, (`TurnState`, `Twist`) out, like the navigator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from core.params import require_positive
from core.types import STOP, Twist


@dataclass(frozen=True, slots=True)
class TurnParams:
    """How a run turns on the spot."""

    gain: float = 1.5
    """omega = gain x angle left (1/s)."""
    omega_max_radps: float = 0.6
    """Fastest turn rate (rad/s): ~34 deg/s, half a turn in ~6 s."""
    omega_min_radps: float = 0.12
    """Slowest commanded turn rate while the turn is not done (rad/s)."""
    tolerance_deg: float = 2.0
    """The turn is done when the angle left is within this (deg)."""
    timeout_s: float = 30.0
    """A turn not done after this long (s) stops the run."""

    def __post_init__(self) -> None:
        for name in ("gain", "omega_max_radps", "omega_min_radps", "tolerance_deg", "timeout_s"):
            require_positive(f"turn.{name}", getattr(self, name))
        if self.omega_min_radps > self.omega_max_radps:
            raise ValueError("turn.omega_min_radps must not exceed turn.omega_max_radps")


@dataclass(frozen=True, slots=True)
class TurnState:
    """A turn on the spot in progress.

    Attributes
    ----------
    angle_rad : the whole turn asked for (rad, CCW positive).
    turned_rad : how far the odometry says the robot has turned so far (rad, CCW positive).
    last_theta_rad : the odometry heading at the last step (rad).
    started_s : when the turn started (s, the runtime clock).
    """

    angle_rad: float
    turned_rad: float
    last_theta_rad: float
    started_s: float

    @property
    def left_rad(self) -> float:
        """The angle still to turn (rad, CCW positive)."""
        return self.angle_rad - self.turned_rad


def start_turn(angle_rad: float, theta_rad: float, t_s: float) -> TurnState:
    """A turn by `angle_rad` (CCW positive) from odometry heading `theta_rad` at `t_s`."""
    if not (math.isfinite(angle_rad) and math.isfinite(theta_rad) and abs(angle_rad) <= math.pi):
        raise ValueError(f"a turn on the spot is at most half a turn, got {angle_rad!r} rad")
    return TurnState(float(angle_rad), 0.0, float(theta_rad), float(t_s))


def turn_step(
    state: TurnState, theta_rad: float, params: TurnParams
) -> tuple[TurnState, Twist, bool]:
    """One control step at odometry heading `theta_rad`: the new state, the command and
    whether the turn is done (the command is then `STOP`)."""
    step = math.remainder(theta_rad - state.last_theta_rad, math.tau)
    state = replace(state, turned_rad=state.turned_rad + step, last_theta_rad=float(theta_rad))
    left = state.left_rad
    if abs(left) <= math.radians(params.tolerance_deg):
        return state, STOP, True
    rate = min(max(params.gain * abs(left), params.omega_min_radps), params.omega_max_radps)
    return state, Twist(0.0, math.copysign(rate, left)), False


def turn_for(heading_deg: float, max_heading_deg: float) -> float:
    """The turn (rad, CCW positive) that brings a robot at `heading_deg` to a direction
    (CCW positive, deg, in [-180, 180]) back onto it: none within `max_heading_deg`."""
    wrapped = math.remainder(heading_deg, 360.0)
    return 0.0 if abs(wrapped) <= max_heading_deg else -math.radians(wrapped)
