"""The motion limits the P3-AT driver clamps to: the lowest of the caller's, the subclass's
and the robot's own (its CONFIGpac), so that a command never asks for more than the robot
allows.

The robot's own values are the current (settable) ones of the CONFIGpac: TransVelMax,
RotVelMax, TransAccel/TransDecel, RotAccel/RotDecel (ARIA clamps to the same); the unsettable
tops (TransVelTop, ...) cap them too. A reported 0 or a field the packet did not carry is
unknown and caps nothing (ARIA would clamp to 0; a P3-AT's FLASH never holds 0 there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from server.drivers.p3at.config_packet import ConfigPacket
from server.drivers.p3at.params import RobotParams


@dataclass(frozen=True, slots=True)
class MotionLimits:
    """Limits in force, SI.

    Attributes
    ----------
    max_speed_mps, max_turn_rate_radps:
        What `set_velocity` clamps to (m/s, rad/s).
    accel_mps2, decel_mps2, turn_accel_radps2, turn_decel_radps2:
        The robot's accelerations in force (m/s^2, rad/s^2): its own, or the lower one the
        caller asked for; None where neither is known.
    """

    max_speed_mps: float
    max_turn_rate_radps: float
    accel_mps2: float | None = None
    decel_mps2: float | None = None
    turn_accel_radps2: float | None = None
    turn_decel_radps2: float | None = None


def _reported(value: int | None) -> float | None:
    """A CONFIGpac value, or None when unknown (absent or 0)."""
    return float(value) if value else None


def _lowest(*values: float | None) -> float | None:
    known = [v for v in values if v is not None]
    return min(known) if known else None


def _mm(value: int | None) -> float | None:
    mm = _reported(value)
    return None if mm is None else mm / 1000.0


def _deg(value: int | None) -> float | None:
    deg = _reported(value)
    return None if deg is None else math.radians(deg)


def motion_limits(
    params: RobotParams,
    config: ConfigPacket | None,
    *,
    max_speed_mps: float,
    max_turn_rate_radps: float,
    accel_mps2: float | None = None,
    turn_accel_radps2: float | None = None,
) -> MotionLimits:
    """Combine the caller's limits, the subclass limits and the robot's CONFIGpac.

    Parameters
    ----------
    params:
        Subclass parameters (absolute MaxVelocity / MaxRVelocity).
    config:
        The robot's CONFIGpac, or None if it sent none (then the subclass limits apply).
    max_speed_mps, max_turn_rate_radps:
        The caller's maxima (m/s, rad/s).
    accel_mps2, turn_accel_radps2:
        Accelerations the caller asks for (m/s^2, rad/s^2), or None to keep the robot's.
    """
    c = config or ConfigPacket()
    speed = _lowest(max_speed_mps, params.max_speed_mps, _mm(c.trans_vel_max), _mm(c.trans_vel_top))
    turn = _lowest(
        max_turn_rate_radps,
        params.max_turn_rate_radps,
        _deg(c.rot_vel_max),
        _deg(c.rot_vel_top),
    )
    assert speed is not None and turn is not None  # the caller's values are always known
    return MotionLimits(
        max_speed_mps=speed,
        max_turn_rate_radps=turn,
        accel_mps2=_lowest(accel_mps2, _mm(c.trans_accel), _mm(c.trans_acc_top)),
        decel_mps2=_lowest(_mm(c.trans_decel), _mm(c.trans_acc_top)),
        turn_accel_radps2=_lowest(turn_accel_radps2, _deg(c.rot_accel), _deg(c.rot_acc_top)),
        turn_decel_radps2=_lowest(_deg(c.rot_decel), _deg(c.rot_acc_top)),
    )
