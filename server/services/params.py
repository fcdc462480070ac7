"""Tunables of the services layer (navigation maths parameters live in `core.params`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Literal


@dataclass(frozen=True, slots=True)
class ServiceParams:
    """Tunables of the services layer (not navigation maths: those are `core.params`).

    Attributes
    ----------
    deadman_s:
        Teleop silence (wall-clock s) after which a moving robot is braked at its maximum
        deceleration (the one dead-man setting: the WebSocket layer reads it from here).
        0.35 s, so that the stop is commanded within 0.5 s of the last command, with room
        for a busy machine.
    holder_idle_s:
        Teleop silence (wall-clock s) after which the holder loses the role.
    min_route_m:
        Shortest route teaching may save (m); a shorter one stays an incomplete route.
    max_teleop_mps, max_teleop_radps:
        Teleop clamps.
    loop_hz:
        Target control-loop rate in runtime-clock Hz (the camera rate; paper: 4 Hz).
    idle_hz:
        Loop rate while idle (telemetry only).
    teach_min_step_m, teach_min_rot_rad:
        While teaching, a frame is recorded whenever the robot has moved at least this far
        (or turned this much) since the last recorded frame: i.e. every camera frame while
        moving (every ~6 cm at 0.6 m/s and 10 Hz), none while standing still.
    loc_lost_s:
        Localisation lost: the core reports ``localisation_ok = False`` (its criterion:
        `core.params.QualityParams`, best ICC peak score < 0.10 or belief mass within
        +/-0.21 m of the mode < 0.10, for 8 consecutive frames) and this much longer
        (runtime-clock s; 0 = stop at the first such frame).
    camera_stale_s:
        The newest camera frame older than this (runtime clock), or no new frame for this
        long, stops a run.
    stall_s, stall_min_cmd_mps, stall_max_speed_mps:
        Stall: the robot reports a motor stall, or it was commanded at least
        `stall_min_cmd_mps` forward but moved slower than `stall_max_speed_mps` for
        `stall_s` (runtime clock).
    obstacle_m, obstacle_half_width_m:
        Sonar stop: a front-ring echo whose point lies less than `obstacle_m` ahead of the
        robot's front face and within `obstacle_half_width_m` of its centre line (the P3-AT
        is 0.50 m wide).
    ramp_s:
        Speed ramp at the start of a run (runtime-clock s from 0 to full speed).
    end_slow_m, end_min_mps:
        Within `end_slow_m` of the route end the speed tapers linearly down to `end_min_mps`.
    max_run_s:
        A run that has not reached the end after this long (runtime clock) is stopped
        ("failed to make progress").
    reference_codec:
        Codec of stored reference strips (`server.store.images.CODECS`).
    waypoint_spacing_m, waypoint_settle_m:
        Ground-truth metrics (simulator): waypoints every `waypoint_spacing_m` along the
        taught path, none in turns, none before `waypoint_settle_m` (the start offset is
        still being corrected there; the paper's runs started on the taught start).
    sim_time:
        How the simulator's clock relates to the control loop. ``"lockstep"`` (default):
        the loop owns simulated time and advances it by one camera period per tick (robot
        physics included), pacing itself to at most `time_scale` x real time; the loop
        runs at exactly `loop_hz` simulated Hz on any machine and its computing costs no
        simulated latency (the wall time per tick is reported as ``tick_ms``). ``"free"``:
        simulated time runs on at `time_scale` whatever the loop does (like real hardware).
    reconnect_s:
        While idle, a lost robot link is re-opened every this many wall-clock seconds.
    turn_feedforward:
        Add the taught turn rate to the steering command: omega = -kappa theta_delta +
        v dtheta_ref/dd, with dtheta_ref/dd the teaching odometry's heading change per metre
        at the along-route estimate. Deviation from the paper (pure Eq. 16): a proportional
        law alone lags a turn by omega_ref / kappa (17 deg in a 1 m radius turn at 0.45 m/s),
        which leaves the robot ~30 cm outside the taught path after a 90 deg corner.
    """

    deadman_s: float = 0.35
    holder_idle_s: float = 2.0
    min_route_m: float = 1.0
    max_teleop_mps: float = 0.75
    max_teleop_radps: float = 1.2
    loop_hz: float = 10.0
    idle_hz: float = 5.0
    teach_min_step_m: float = 0.002
    teach_min_rot_rad: float = 0.003
    loc_lost_s: float = 0.0
    camera_stale_s: float = 0.5
    stall_s: float = 1.5
    stall_min_cmd_mps: float = 0.1
    stall_max_speed_mps: float = 0.02
    obstacle_m: float = 0.45
    obstacle_half_width_m: float = 0.35
    ramp_s: float = 1.0
    end_slow_m: float = 0.5
    end_min_mps: float = 0.15
    max_run_s: float = 3600.0
    reference_codec: str = "webp:85"
    waypoint_spacing_m: float = 2.0
    waypoint_settle_m: float = 0.0
    sim_time: Literal["lockstep", "free"] = "lockstep"
    reconnect_s: float = 2.0
    turn_feedforward: bool = True

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> ServiceParams:
        """Parameters from `to_dict()` output; unknown keys are ignored (older recordings)."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not (math.isfinite(value) and value >= 0):
                raise ValueError(f"ServiceParams.{f.name} must be finite and >= 0, got {value}")
        if self.sim_time not in ("lockstep", "free"):
            raise ValueError(f"ServiceParams.sim_time must be lockstep|free, got {self.sim_time!r}")
        for name in ("deadman_s", "holder_idle_s", "loop_hz", "idle_hz", "waypoint_spacing_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ServiceParams.{name} must be > 0")
