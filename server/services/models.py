"""Frozen value types returned by the services (the API turns them into pydantic schemas).

Times: ``*_unix_s`` are wall-clock UNIX seconds (for display); ``*_s`` elsewhere are seconds
of the runtime's clock (simulated time on the simulator).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Literal

from core.global_localisation import Localisation
from core.lateral_check import LateralCheck
from server.drivers.base import RobotState

Mode = Literal["idle", "teaching", "repeating"]
RunState = Literal["running", "completed", "stopped"]
Method = Literal["zk", "matsumoto"]


class StopCode(StrEnum):
    """Why a run (or the robot) stopped. `RunInfo.stop_reason` starts with the value."""

    ESTOP = "e-stop"
    OPERATOR = "stopped by operator"
    LOCALISATION_LOST = "localisation lost"
    CAMERA_STALE = "camera stale"
    LINK_LOST = "robot link lost"
    BUMPER = "bumper"
    STALL = "stall"
    OBSTACLE = "sonar obstacle"
    DEADMAN = "teleop dead-man"
    ERROR = "internal error"
    SHUTDOWN = "shutdown"


@dataclass(frozen=True, slots=True)
class RuntimeStatus:
    """What the runtime is doing now."""

    hardware: Literal["sim", "p3at"]
    mode: Mode
    robot: RobotState | None
    link_ok: bool
    camera_fps: float
    localisation_confidence: float | None
    last_stop_reason: str | None
    teleop_holder: str | None
    speed_limit_mps: float
    teaching_route_id: int | None = None
    active_run_id: int | None = None
    sim_time_s: float | None = None
    estop: bool = False
    estop_reason: str | None = None


@dataclass(frozen=True, slots=True)
class TeachProgress:
    """Live counters of the teaching session in progress."""

    route_id: int
    name: str
    frames: int
    length_m: float
    elapsed_s: float
    max_gap_m: float


@dataclass(frozen=True, slots=True)
class TeachSummary:
    """The result of `teach_stop`."""

    route_id: int
    length_m: float
    frames: int


@dataclass(frozen=True, slots=True)
class ReferenceSummary:
    """The result of a reference selection.

    `bytes` counts the stored reference images; `bytes_per_km` = bytes / route length;
    `mode` which selection placed them ("fixed" or "adaptive", `core.adaptive_selection`);
    `sharp_turns` the sharp turns (runs of sharp references), `sharp_references` the
    references labelled sharp.
    """

    route_id: int
    reference_set_id: int
    count: int
    bytes: int
    bytes_per_km: float
    length_m: float
    sharp_turns: int
    sharp_references: int
    mode: str = "fixed"
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class RouteInfo:
    """One taught route. `complete` is False when teaching never reached `teach_stop`."""

    id: int
    name: str
    created_unix_s: float
    complete: bool
    frames: int
    length_m: float
    reference_set_id: int | None
    reference_count: int | None
    reference_bytes: int | None
    world: str | None = None


@dataclass(frozen=True, slots=True)
class RunStart:
    """A run that started; `notice` says what was done on the operator's behalf."""

    run_id: int
    references_selected: bool = False
    notice: str | None = None
    start_distance_m: float | None = None  # where the run started on the route (m)
    start_heading_deg: float | None = None  # the robot's heading to the route there (deg)
    direction: str = "forward"  # the way the route is followed ("forward" | "reverse")
    turn_deg: float = 0.0  # the turn on the spot before setting off (deg, CCW +)


@dataclass(frozen=True, slots=True)
class Localised:
    """Where the robot was found on a route (`core.global_localisation.Localisation`) and
    whether a run may start there: `hint` (with `detail`, the reason) when it may not.
    `length_m` is the route's length; `notice` what was done on the operator's behalf."""

    found: Localisation
    length_m: float
    hint: str | None = None
    detail: str | None = None
    notice: str | None = None
    lateral: LateralCheck | None = None

    @property
    def on_route(self) -> bool:
        """Found on the route clearly enough, and not beside the taught path."""
        return self.found.on_route and not (self.lateral is not None and self.lateral.beside)


@dataclass(frozen=True, slots=True)
class RunInfo:
    """One autonomous run.

    `metrics` (simulator only, else ``{}`` while running) has ``"lateral_cm"`` and
    ``"along_cm"`` = ``{"max", "avg", "std"}`` over the waypoints, ``"waypoints"`` (count),
    ``"completed"`` (bool), ``"loop_hz"`` (achieved navigation rate, runtime-clock Hz),
    ``"distance_m"``, ``"duration_s"``.
    """

    id: int
    route_id: int
    method: Method
    state: RunState
    progress: float
    stop_reason: str | None
    stop_code: str | None
    metrics: dict[str, Any]
    started_unix_s: float
    frames: int
    condition: str | None = None
    direction: str = "forward"  # the way the route is followed ("forward" | "reverse")
    experiences: tuple[int, ...] = ()  # the experiences it navigated with (issue 18)
    kept_as: int | None = None  # the experience kept from it, if any


@dataclass(frozen=True, slots=True)
class ExperienceInfo:
    """A kept experience of a route (issue 18, `server.services.experiences`).

    `run_id` is the run it was kept from (None once that run is gone), `count` its
    references (those of `reference_set_id`, which it aligns with), `bytes` their encoded
    strips, `condition` the run's (simulator).
    """

    id: int
    route_id: int
    run_id: int | None
    reference_set_id: int
    count: int
    bytes: int
    created_unix_s: float
    condition: str | None = None
