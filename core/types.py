"""Frozen SI value types shared across the core and the server.

Units: metres, radians, seconds. World frame: x forward at the route start, y left, yaw
counter-clockwise positive (REP-103).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose: position (m) and heading (rad, CCW positive)."""

    x_m: float
    y_m: float
    theta_rad: float


@dataclass(frozen=True, slots=True)
class Twist:
    """A velocity command: forward speed (m/s) and turn rate (rad/s, CCW positive)."""

    v_mps: float
    omega_radps: float


STOP = Twist(0.0, 0.0)


@dataclass(frozen=True, slots=True)
class OdometryIncrement:
    """Motion reported by odometry since the previous step.

    Attributes
    ----------
    left_m, right_m:
        Distance travelled by the left and right wheels (m, forward positive).
    dtheta_rad:
        Heading change (rad, CCW positive) as the robot reports it. For a skid-steered
        P3-AT this comes from the robot's own odometry, not from (right - left) / track.
    """

    left_m: float
    right_m: float
    dtheta_rad: float

    @property
    def distance_m(self) -> float:
        """Distance travelled by the robot centre (m)."""
        return 0.5 * (self.left_m + self.right_m)

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.left_m, self.right_m, self.dtheta_rad))


ZERO_MOTION = OdometryIncrement(0.0, 0.0, 0.0)
