"""The services facade: one `Runtime` per process, built in the FastAPI lifespan.

The API layer and the viser view talk only to this object. It owns the hardware, the route
store, the teleop dead-man watchdog, the teaching recorder and the autonomous-run loop.
Every failure path leaves the robot stopped.

Thread model: public methods may be called from any thread (they take `_lock` briefly);
the control loop and the watchdog run in their own daemon threads started by `start()`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from core.types import Pose2D
from server.services.errors import (
    Conflict,
    HardwareUnavailable,
    InvalidRequest,
    NotFound,
    ServiceError,
)
from server.services.models import (
    Method,
    ReferenceSummary,
    RouteInfo,
    RunInfo,
    RuntimeStatus,
    StopCode,
    TeachProgress,
    TeachSummary,
)
from server.services.telemetry import Telemetry

if TYPE_CHECKING:
    from server.config import Settings
    from server.services.hardware import Hardware

__all__ = [
    "Conflict",
    "HardwareUnavailable",
    "InvalidRequest",
    "NotFound",
    "ReferenceSummary",
    "RouteInfo",
    "RunInfo",
    "Runtime",
    "RuntimeStatus",
    "ServiceError",
    "ServiceParams",
    "StopCode",
    "TeachProgress",
    "TeachSummary",
]


@dataclass(frozen=True, slots=True)
class ServiceParams:
    """Tunables of the services layer (not navigation maths: those are `core.params`).

    Attributes
    ----------
    deadman_s:
        Teleop silence (wall-clock s) after which the robot is stopped.
    max_teleop_mps, max_teleop_radps:
        Teleop clamps.
    loop_hz:
        Target control-loop rate in runtime-clock Hz (camera rate).
    idle_hz:
        Loop rate while idle (telemetry only).
    teach_min_step_m, teach_min_rot_rad:
        A teaching frame is recorded when the robot has moved at least this far (or turned
        this much) since the last recorded frame; every frame while moving.
    loc_lost_s:
        Localisation lost = the navigator reports `localisation_ok = False` continuously for
        this long (runtime-clock s).
    camera_stale_s:
        A frame older than this (or no new frame for this long) stops the run.
    stall_s:
        Commanded forward but the wheels report no motion (or the robot reports a stall)
        for this long.
    obstacle_m, obstacle_half_width_m:
        Sonar stop: an echo in front of the robot, closer than `obstacle_m` and within
        `obstacle_half_width_m` of the robot's centre line.
    ramp_s:
        Speed ramp at the start of a run (s from 0 to full speed).
    end_slow_m:
        Distance before the route end over which the speed tapers to `end_min_mps`.
    """

    deadman_s: float = 0.5
    max_teleop_mps: float = 0.75
    max_teleop_radps: float = 1.2
    loop_hz: float = 10.0
    idle_hz: float = 5.0
    teach_min_step_m: float = 0.001
    teach_min_rot_rad: float = 0.002
    loc_lost_s: float = 2.0
    camera_stale_s: float = 0.5
    stall_s: float = 1.5
    obstacle_m: float = 0.45
    obstacle_half_width_m: float = 0.35
    ramp_s: float = 1.0
    end_slow_m: float = 0.5
    end_min_mps: float = 0.15


class Runtime:
    """The one facade over hardware, store and services.

    Parameters
    ----------
    settings:
        Server settings (hardware kind, routes_db, nav params file).
    hardware:
        Prebuilt hardware (tests, `retrace eval`); default `build_hardware(settings)`.
    params:
        Services tunables; default `ServiceParams()`.
    """

    def __init__(
        self,
        settings: Settings,
        *,
        hardware: Hardware | None = None,
        params: ServiceParams | None = None,
    ) -> None:
        self.settings = settings
        self.params = params if params is not None else ServiceParams()
        self.telemetry = Telemetry()
        self._hardware = hardware
        raise NotImplementedError("skeleton")

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Open the hardware and start the control loop and the dead-man watchdog."""
        raise NotImplementedError

    def close(self) -> None:
        """Stop any run or teaching, stop the robot, close hardware and store. Idempotent."""
        raise NotImplementedError

    @property
    def hardware(self) -> Hardware:
        """The hardware bundle (raises `HardwareUnavailable` before `start()`)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ status
    def status(self) -> RuntimeStatus:
        raise NotImplementedError

    # ------------------------------------------------------------------ teleop / safety
    def teleop_command(self, client_id: str, v_mps: float, omega_radps: float) -> None:
        """Drive by hand: clamped; the robot stops if no command arrives for `deadman_s`.

        Raises `Conflict` while repeating or while another client holds teleop (a holder
        that has been silent longer than `deadman_s` loses it).
        """
        raise NotImplementedError

    def teleop_release(self, client_id: str) -> None:
        """Stop the robot and release teleop (no-op if `client_id` does not hold it)."""
        raise NotImplementedError

    def estop(self, reason: str = "operator") -> None:
        """Emergency stop: always works, stops any run; teaching keeps what it recorded."""
        raise NotImplementedError

    def set_speed_limit(self, mps: float) -> None:
        """Cap the autonomous speed (m/s, > 0)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ teaching
    def teach_start(self, name: str) -> int:
        """Start recording a new route; returns its id. `Conflict` if busy."""
        raise NotImplementedError

    def teach_stop(self) -> TeachSummary:
        """Finish teaching: the route is marked complete. `Conflict` if not teaching."""
        raise NotImplementedError

    def teach_progress(self) -> TeachProgress | None:
        """Live counters, or None when not teaching."""
        raise NotImplementedError

    # ------------------------------------------------------------------ routes
    def list_routes(self) -> list[RouteInfo]:
        raise NotImplementedError

    def get_route(self, route_id: int) -> RouteInfo:
        raise NotImplementedError

    def route_path(self, route_id: int) -> NDArray[np.float64]:
        """The taught odometry path, `(N, 3)` x_m, y_m, theta_rad (for display)."""
        raise NotImplementedError

    def rename_route(self, route_id: int, name: str) -> RouteInfo:
        raise NotImplementedError

    def delete_route(self, route_id: int) -> None:
        """Delete a route with its frames, reference sets and runs. `Conflict` if in use."""
        raise NotImplementedError

    def route_thumbnail(self, route_id: int) -> bytes:
        """A PNG of the route's first panorama."""
        raise NotImplementedError

    # ------------------------------------------------------------------ references
    def select_references(
        self,
        route_id: int,
        max_separation_m: float,
        max_rotation_deg: float,
        sharp_turn_threshold: float | None = None,
    ) -> ReferenceSummary:
        """Run the core's reference selection on the stored teaching frames; store the set."""
        raise NotImplementedError

    # ------------------------------------------------------------------ runs
    def start_run(self, route_id: int, method: Method = "zk") -> int:
        """Repeat a route autonomously from where the robot stands (its start).

        Uses the route's newest reference set (selected with default parameters if none).
        """
        raise NotImplementedError

    def get_run(self, run_id: int) -> RunInfo:
        raise NotImplementedError

    def stop_run(self, run_id: int) -> RunInfo:
        raise NotImplementedError

    def list_runs(self, route_id: int | None = None) -> list[RunInfo]:
        raise NotImplementedError

    def wait_run(self, run_id: int, timeout_s: float | None = None) -> RunInfo:
        """Block until the run is no longer running (or wall-clock `timeout_s`)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ simulator
    def sim_reset(
        self, x_m: float, y_m: float, theta_deg: float, condition: str | None = None
    ) -> None:
        """Place the simulated robot (world frame) and set the lighting condition."""
        raise NotImplementedError

    def sim_truth(self) -> Pose2D:
        """Ground-truth pose of the simulated robot (`HardwareUnavailable` on real hardware)."""
        raise NotImplementedError
