"""Safety stops and the speed schedule of autonomous runs: pure functions of the inputs.

Each check returns None (all clear) or a `SafetyStop` with a `StopCode` and a sentence for
the operator. The run loop (`server.services.runtime`) applies them every tick before the
navigator's command is sent; any stop leaves the robot stopped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.types import Twist
from server.drivers.base import RobotState, SonarPose
from server.services.models import StopCode
from server.services.params import ServiceParams

#: Sonars 0..7 are the front ring (ARCOS SIP order); the rear ring is not used going forward.
FRONT_RING = 8


@dataclass(frozen=True, slots=True)
class SafetyStop:
    """Why the robot must stop now."""

    code: StopCode
    detail: str

    @property
    def reason(self) -> str:
        """Operator-facing text: ``"<code>: <detail>"``."""
        return f"{self.code.value}: {self.detail}" if self.detail else self.code.value


def check_bumpers(state: RobotState) -> SafetyStop | None:
    """Any bumper pressed."""
    if state.bumpers:
        return SafetyStop(StopCode.BUMPER, f"bumper contact (mask 0x{state.bumpers:04x})")
    return None


def sonar_obstacle(
    sonar_m: tuple[float, ...], params: ServiceParams, sonars: tuple[SonarPose, ...]
) -> tuple[int, float] | None:
    """The nearest front-ring echo inside the stopping box, as (sonar index, range m).

    Each echo is placed in the robot frame from its transducer's pose (`sonars`, the robot's
    `sonar_poses`); the box spans from the robot's front face (the foremost front
    transducer) to `obstacle_m` beyond it, `obstacle_half_width_m` either side of the centre
    line. Non-finite and non-positive ranges are "no echo".
    """
    front = sonars[:FRONT_RING]
    if not front:
        return None
    front_x = max(s.x_m for s in front)
    best: tuple[int, float] | None = None
    for i, (r, s) in enumerate(zip(sonar_m[:FRONT_RING], front, strict=False)):
        if not (math.isfinite(r) and r > 0):
            continue
        x = s.x_m + r * math.cos(s.angle_rad)
        y = s.y_m + r * math.sin(s.angle_rad)
        inside = (
            front_x - 0.05 <= x < front_x + params.obstacle_m
            and abs(y) <= params.obstacle_half_width_m
        )
        if inside and (best is None or r < best[1]):
            best = (i, r)
    return best


def check_sonar(
    state: RobotState, params: ServiceParams, sonars: tuple[SonarPose, ...]
) -> SafetyStop | None:
    hit = sonar_obstacle(state.sonar_m, params, sonars)
    if hit is None:
        return None
    return SafetyStop(StopCode.OBSTACLE, f"echo at {hit[1]:.2f} m (sonar {hit[0]})")


class StallMonitor:
    """Stall: the robot reports stalled motors, or commanded forward but not moving.

    `update(t_s, state, commanded_v)` returns a `SafetyStop` once the condition has held
    for `params.stall_s` (runtime-clock s).
    """

    def __init__(self, params: ServiceParams) -> None:
        self.params = params
        self._since: float | None = None

    def update(self, t_s: float, state: RobotState, commanded_v_mps: float) -> SafetyStop | None:
        if state.stalled:
            return SafetyStop(StopCode.STALL, "the robot reports a motor stall")
        p = self.params
        stuck = commanded_v_mps >= p.stall_min_cmd_mps and abs(state.v_mps) < p.stall_max_speed_mps
        if not stuck:
            self._since = None
            return None
        if self._since is None:
            self._since = t_s
        if t_s - self._since >= p.stall_s:
            return SafetyStop(
                StopCode.STALL,
                f"commanded {commanded_v_mps:.2f} m/s but not moving for {t_s - self._since:.1f} s",
            )
        return None


def schedule_speed(
    command: Twist,
    *,
    elapsed_s: float,
    remaining_m: float,
    speed_limit_mps: float,
    params: ServiceParams,
) -> Twist:
    """The navigator's command after the run's speed schedule.

    Forward speed: at most `speed_limit_mps`; ramped up linearly over `ramp_s` from the
    start (from 20 % so the robot gets going); tapered over the last `end_slow_m` down to
    `end_min_mps`. The turn rate is the navigator's (Eq. 16), unchanged. Ours: the paper
    ran at constant speed per section.
    """
    v = min(command.v_mps, speed_limit_mps)
    if v <= 0.0:  # the navigator never reverses; STOP stays STOP
        return Twist(0.0, command.omega_radps)
    if params.ramp_s > 0:
        v *= min(1.0, 0.2 + 0.8 * max(elapsed_s, 0.0) / params.ramp_s)
    if params.end_slow_m > 0 and remaining_m < params.end_slow_m:
        taper = params.end_min_mps + (v - params.end_min_mps) * max(remaining_m, 0.0) / (
            params.end_slow_m
        )
        v = min(v, max(taper, params.end_min_mps))
    return Twist(v, command.omega_radps)
