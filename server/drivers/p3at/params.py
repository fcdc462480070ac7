"""P3-AT robot parameters by subclass (`p3at` vs `p3at-sh`), in SI where possible.

Values from ARIA `params/p3at.p` / `params/p3at-sh.p` as summarised in
`../shared/notes/p3at-protocol.md` section 9. The subclass comes from the SYNC2 reply; an
unknown subclass is an error (no silent default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from server.drivers.base import SonarPose


def _sonar(x_mm: float, y_mm: float, angle_deg: float) -> SonarPose:
    return SonarPose(x_mm / 1000.0, y_mm / 1000.0, math.radians(angle_deg))


# Front ring 0-7 (left to right), rear ring 8-15 (right to left), P3-AT layout.
P3AT_SONAR: tuple[SonarPose, ...] = (
    _sonar(147, 136, 90),
    _sonar(193, 119, 50),
    _sonar(227, 79, 30),
    _sonar(245, 27, 10),
    _sonar(245, -27, -10),
    _sonar(227, -79, -30),
    _sonar(193, -119, -50),
    _sonar(147, -136, -90),
    _sonar(-144, -136, -90),
    _sonar(-189, -119, -130),
    _sonar(-223, -79, -150),
    _sonar(-241, -27, -170),
    _sonar(-241, 27, 170),
    _sonar(-223, 79, 150),
    _sonar(-189, 119, 130),
    _sonar(-144, 136, 90),
)


@dataclass(frozen=True, slots=True)
class RobotParams:
    """Conversion factors and limits of one robot subclass.

    Attributes
    ----------
    dist_conv_mm:
        Millimetres per XPOS/YPOS unit (DistConvFactor).
    angle_conv_rad:
        Radians per THPOS unit (2*pi/4096).
    vel_conv:
        mm/s per wheel-velocity unit (VelConvFactor).
    range_conv:
        mm per sonar range unit (RangeConvFactor).
    diff_conv:
        rad/s per mm/s of (R - L)/2 (DiffConvFactor); the effective skid-steer track is
        ``2 / diff_conv`` mm.
    vel2_divisor:
        mm/s per VEL2 unit.
    max_speed_mps, max_turn_rate_radps:
        Absolute limits (MaxVelocity, MaxRVelocity).
    """

    robot_class: str
    subclass: str
    dist_conv_mm: float
    angle_conv_rad: float = 2.0 * math.pi / 4096.0
    vel_conv: float = 1.0
    range_conv: float = 1.0
    diff_conv: float = 0.0034
    vel2_divisor: float = 20.0
    max_speed_mps: float = 1.2
    max_turn_rate_radps: float = math.radians(300.0)
    sonar: tuple[SonarPose, ...] = P3AT_SONAR

    @property
    def effective_track_m(self) -> float:
        """Skid-steer effective track (m) implied by DiffConvFactor: 2 / 0.0034 mm."""
        return 2.0 / self.diff_conv / 1000.0


ROBOT_PARAMS: dict[str, RobotParams] = {
    "p3at": RobotParams("Pioneer", "p3at", dist_conv_mm=0.465),
    # The SH controller reports positions in mm.
    "p3at-sh": RobotParams("Pioneer", "p3at-sh", dist_conv_mm=1.0),
}


def params_for_subclass(subclass: str) -> RobotParams:
    """Parameters for a SYNC2 subclass string (case-insensitive).

    Raises
    ------
    KeyError
        For an unknown subclass, naming the known ones.
    """
    key = subclass.strip().lower()
    try:
        return ROBOT_PARAMS[key]
    except KeyError:
        known = ", ".join(sorted(ROBOT_PARAMS))
        raise KeyError(f"unknown robot subclass {subclass!r} (known: {known})") from None
