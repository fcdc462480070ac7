"""The services facade: one `Runtime` per process, built by the app or a command.

The API layer and the viser view talk only to this object. It wires the parts, each with
one job, and keeps the public methods the API uses:

- `RobotGate` (`command.py`): the one door to the robot — every motion command goes through
  its lock, so a stop or e-stop issued from another thread can never be overtaken by a
  command computed just before; while its E-STOP is latched nothing moves the robot until
  `release_estop()`;
- `TeleopGate` (`teleop.py`): the teleop holder, its dead-man watchdog (wall clock: brakes
  the robot when the holder has been silent for `deadman_s`), clamps and limits;
- `ControlLoop` (`control.py`): the control thread at `ServiceParams.loop_hz` of the
  hardware clock (simulated time on the simulator, normally in lockstep, see
  `server.sim.clock`): senses, unwarps and hands each `Tick` to `_on_tick` here, which
  publishes telemetry and passes the tick to teaching or the run;
- `TeachController` (`teaching.py`), `RunController` (`runs.py`), `RouteCatalog`
  (`routes.py`): teaching, autonomous runs and their stop rules, routes and references;
- `JunctionService` (`junctions.py`): junctions between the routes (scanned after each
  teach and each reference selection, held to the map, the operator's);
- `NetworkService` (`network.py`): places, the map and mission plans;
- the `BackgroundWriter` thread that commits teaching frames and run samples (so disk
  latency never stalls steering).

The hardware comes in built (`server.hardware.build_hardware`): the services never import
the simulator, and see it only through `SimControl`. Every failure path leaves the robot
stopped. Public methods may be called from any thread.

Safety stops of a run (each recorded with a `StopCode` and a sentence for the operator):
e-stop, localisation lost (the core's `localisation_ok` criterion), camera stale (no new
frame, or the newest older than `camera_stale_s`), robot link lost (`LinkLost` from the
driver), bumper, stall (reported by the robot, or commanded but not moving), sonar obstacle
in the stopping box ahead, operator stop, internal error, shutdown.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from core.adaptive_selection import SelectionMode
from core.camera import CameraModel
from core.global_localisation import Direction
from core.params import NavParams
from core.types import Pose2D
from server.drivers.base import Robot
from server.drivers.errors import DriverError
from server.services.activity import Activity
from server.services.command import RobotGate
from server.services.control import ControlLoop, Tick
from server.services.errors import (
    HardwareUnavailable,
    InvalidRequest,
    ServiceError,
)
from server.services.exchange.service import DataExchange
from server.services.experiences import ExperienceCatalog
from server.services.junctions import JunctionService
from server.services.missions import MissionController
from server.services.models import (
    ExperienceInfo,
    Localised,
    Method,
    Mode,
    ReferenceSummary,
    RouteInfo,
    RunInfo,
    RunStart,
    RuntimeStatus,
    StopCode,
    TeachProgress,
    TeachSummary,
)
from server.services.network import NetworkService
from server.services.network_data import NetworkData
from server.services.params import ServiceParams
from server.services.ports import Hardware
from server.services.recorder import BackgroundWriter
from server.services.routes import RouteCatalog
from server.services.runs import RunController
from server.services.safety import SafetyStop
from server.services.teaching import TeachController
from server.services.telemetry import Telemetry
from server.services.teleop import TeleopGate, TeleopLimits
from server.services.topics import PanoramaTopic, PoseTopic, StatusTopic, TeachTopic
from server.store import RouteDeletion, RouteStore

log = logging.getLogger(__name__)


class Runtime:
    """The one facade over hardware, store and services.

    Parameters
    ----------
    routes_db:
        The route database's directory.
    hardware:
        The hardware to drive (built, not opened: `start()` opens it).
    max_speed_mps, max_turn_rate_dps:
        The robot's limits: the speed limit's ceiling and the teleop turn-rate cap.
    params:
        Services tunables; default `ServiceParams()`.
    nav_params:
        Navigation parameters; default the paper's.
    camera_model:
        Loads the camera model of `hardware.camera_file` (the app reads the file).
    """

    def __init__(
        self,
        routes_db: Path,
        hardware: Hardware,
        *,
        max_speed_mps: float,
        max_turn_rate_dps: float,
        camera_model: Callable[[Path], CameraModel],
        params: ServiceParams | None = None,
        nav_params: NavParams | None = None,
    ) -> None:
        self.routes_db = Path(routes_db)
        self.params = params if params is not None else ServiceParams()
        self.nav_params = nav_params if nav_params is not None else NavParams()
        self.max_speed_mps = float(max_speed_mps)
        self.telemetry = Telemetry()
        self.store = RouteStore.open_in(self.routes_db)
        self.writer = BackgroundWriter()
        self._hardware = hardware
        self._lock = threading.Lock()  # lifecycle flags, speed limit, last stop reason
        self._started = False
        self._closed = False
        self._speed_limit = self.max_speed_mps
        self._last_stop_reason: str | None = None
        self.activity = Activity()
        self.gate = RobotGate(self._robot_or_none)
        self.teleop = TeleopGate(
            self.gate,
            TeleopLimits(
                v_mps=self.params.max_teleop_mps,
                w_radps=min(self.params.max_teleop_radps, math.radians(max_turn_rate_dps)),
                deadman_s=self.params.deadman_s,
                holder_idle_s=self.params.holder_idle_s,
            ),
            refusal=self._teleop_refusal,
            speed_limit=lambda: self._speed_limit,
            on_stop=self._note_stop,
            clock=hardware.clock.now,
        )
        self.control = ControlLoop(
            hardware,
            self.params,
            self.activity,
            on_tick=self._on_tick,
            on_tick_wall=self._on_tick_wall,
            on_error=self.gate.stop,
            camera_model=lambda: camera_model(hardware.camera_file),
        )
        network_data = NetworkData(self.store, self.nav_params)
        self.junctions = JunctionService(network_data, busy=lambda: self.activity.run is not None)
        self.network = NetworkService(network_data, recent_panorama=self.control.recent_panorama)
        self.routes = RouteCatalog(
            self.store, self.activity, self.nav_params, self.params,
            on_references=self.junctions.scan_later,
        )  # fmt: skip
        self.missions = MissionController(
            self.store, self.network, self,
            truth=lambda: hardware.sim.truth() if hardware.sim is not None else None,
        )  # fmt: skip
        self.teaching = TeachController(
            self.store,
            self.activity,
            hardware,
            self.params,
            self.writer,
            robot_state=lambda: self.control.robot_state,
            on_change=self._publish_status,
        )
        self.exchange = DataExchange(
            self.store, self.params, self.nav_params, camera_model=self.control.camera_model
        )
        self.experiences = ExperienceCatalog(
            self.store, self.routes.load,
            in_use=lambda: run.experience_ids if (run := self.activity.run) else (),
            require_idle=self.activity.require_idle,
        )  # fmt: skip
        self.runs = RunController(
            self.store,
            self.activity,
            hardware,
            self.gate,
            self.writer,
            self.telemetry,
            self.routes,
            self.params,
            self.nav_params,
            speed_limit=lambda: self._speed_limit,
            loop_running=self._loop_running,
            on_stop_reason=self._set_stop_reason,
            on_change=self._publish_status,
        )

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Open the hardware and start the control loop and the dead-man watchdog."""
        with self._lock:
            if self._started:
                return
            if self._closed:
                raise ServiceError("runtime is closed")
            try:
                self._hardware.open()
            except DriverError as error:
                raise HardwareUnavailable(f"cannot open the hardware: {error}") from error
            self._started = True
        self.writer.start()
        self.teleop.start()
        self.control.start()

    def close(self) -> None:
        """Stop any run or teaching, stop the robot, close hardware and store. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            started = self._started
        self.teleop.close()
        self.missions.close()  # its run stops while the loop still runs
        self.control.stop()
        self.junctions.close()
        self._wait_for_finishing_runs()
        if self.activity.run is not None:
            self.runs.finish(SafetyStop(StopCode.SHUTDOWN, "the server shut down"))
        with self.activity.lock:
            self.activity.teach = None  # the route stays incomplete: teaching never stopped
        if started:
            self.gate.stop()
        with contextlib.suppress(Exception):
            self._hardware.close()
        self.writer.close()
        self.store.close()

    def _wait_for_finishing_runs(self, max_s: float = 600.0) -> None:
        """A run the control loop has just ended may still be flushing its recording
        (`RunController.finish`, which waits while the writer makes progress); closing the
        store under it would lose the run's final record. `max_s` is a last-resort bound."""
        deadline = time.monotonic() + max_s
        while time.monotonic() < deadline:
            if not self.runs.finishing() or not self.control.alive:
                return
            time.sleep(0.05)
        log.error("closing while a run's recording is still being flushed")

    def __enter__(self) -> Runtime:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def hardware(self) -> Hardware:
        """The hardware bundle (raises `HardwareUnavailable` before `start()`)."""
        self._require_started()
        return self._hardware

    def _require_started(self) -> None:
        if not self._started:
            raise HardwareUnavailable("the runtime has not been started")

    @property
    def clock_now(self) -> float:
        """Runtime-clock seconds (simulated time on the simulator)."""
        return self.hardware.clock.now()

    @property
    def loop_errors(self) -> int:
        """Control ticks that raised (each stopped the robot)."""
        return self.control.loop_errors

    # ------------------------------------------------------------------ status
    def mode(self) -> Mode:
        return self.activity.mode()

    def status(self) -> RuntimeStatus:
        hw = self._hardware
        with self.activity.lock:  # one read: mode and the active ids always agree
            run, teach = self.activity.run, self.activity.teach
        mode: Mode = "repeating" if run is not None else "teaching" if teach else "idle"
        out = run.last_output if run is not None else None
        estop = self.gate.estop_state
        return RuntimeStatus(
            hardware="sim" if hw.kind == "sim" else "p3at",
            mode=mode,
            robot=self.control.robot_state,
            link_ok=self.control.link_ok,
            camera_fps=self.control.camera_fps,
            localisation_confidence=None if out is None else float(out.diagnostics.concentration),
            last_stop_reason=self._last_stop_reason,
            teleop_holder=self.teleop.holder,
            speed_limit_mps=self._speed_limit,
            teaching_route_id=None if teach is None else teach.route_id,
            active_run_id=None if run is None else run.run_id,
            sim_time_s=hw.clock.now() if hw.sim is not None and self._started else None,
            estop=estop.latched,
            estop_reason=estop.reason,
        )

    # ------------------------------------------------------------------ teleop / safety
    def teleop_command(
        self, client_id: str, v_mps: float, omega_radps: float
    ) -> tuple[float, float]:
        """Drive by hand (see `TeleopGate.command`); returns the clamped command sent.
        `HardwareUnavailable` before `start()`."""
        if not self._started:
            raise HardwareUnavailable("the runtime has not been started")
        return self.teleop.command(client_id, v_mps, omega_radps)

    def teleop_release(self, client_id: str) -> None:
        """Brake the robot and release teleop (no-op if `client_id` does not hold it)."""
        self.teleop.release(client_id)

    def estop(self, reason: str = "operator") -> None:
        """Emergency stop: always works. Latches (nothing moves the robot until
        `release_estop()`), brakes at maximum deceleration, drops every teleop holder and
        stops any run; teaching keeps what it recorded."""
        stop = SafetyStop(StopCode.ESTOP, reason)
        # latched first (the loop's send checks the latch), so no lock needs holding here
        # while another may wait for store work
        latched = self.gate.latch(stop.reason)
        self._set_stop_reason(latched.reason)
        self.missions.abort(f"{StopCode.ESTOP.value}: {reason}")  # no further leg starts
        self.runs.request_stop(stop)
        self.teleop.drop(stop.reason)
        self.teleop.broadcast({"type": "estop", "detail": stop.reason})
        self.runs.wait_ended(1.0)
        self._publish_status()

    def release_estop(self) -> None:
        """Release a latched E-STOP; the robot stays at rest until it is commanded."""
        self.gate.release()
        self.teleop.broadcast({"type": "estop_released"})
        self._publish_status()

    def set_speed_limit(self, mps: float) -> None:
        """Cap the autonomous and teleop speed (m/s, > 0)."""
        if not (math.isfinite(mps) and mps > 0):
            raise InvalidRequest(f"speed limit must be a positive number, got {mps!r}")
        with self._lock:
            self._speed_limit = min(float(mps), self.max_speed_mps)

    def _teleop_refusal(self) -> str | None:
        # no lock: called under the gate's lock, which must never wait for store work
        if self.activity.run is not None:
            return "an autonomous run is active; stop it before driving by hand"
        return None

    def _note_stop(self, reason: str) -> None:
        self._set_stop_reason(reason)
        self._publish_status()

    def _set_stop_reason(self, reason: str | None) -> None:
        with self._lock:
            self._last_stop_reason = reason

    # ------------------------------------------------------------------ teaching
    def teach_start(self, name: str) -> int:
        """Start recording a new route; returns its id. `Conflict` if busy."""
        self._require_started()
        return self.teaching.start(name)

    def teach_stop(self) -> TeachSummary:
        summary = self.teaching.stop()
        self.junctions.scan_later(summary.route_id, "teach")  # junctions with the taught routes
        return summary

    def teach_progress(self) -> TeachProgress | None:
        return self.teaching.progress()

    # ------------------------------------------------------------------ delegated to the parts
    # (their docstrings say what each does)
    def list_routes(self) -> list[RouteInfo]:
        return self.routes.list_routes()

    def get_route(self, route_id: int) -> RouteInfo:
        return self.routes.info(route_id)

    def route_path(self, route_id: int) -> NDArray[np.float64]:
        return self.routes.path(route_id)

    def route_truth_path(self, route_id: int) -> NDArray[np.float64]:
        return self.routes.truth_path(route_id)

    def rename_route(self, route_id: int, name: str) -> RouteInfo:
        return self.routes.rename(route_id, name)

    def delete_route(self, route_id: int) -> RouteDeletion:
        return self.routes.delete(route_id)

    def route_thumbnail(self, route_id: int) -> bytes:
        return self.routes.thumbnail(route_id)

    def select_references(
        self,
        route_id: int,
        max_separation_m: float | None = None,
        max_rotation_deg: float | None = None,
        sharp_turn_threshold: float | None = None,
        *,
        mode: SelectionMode = "fixed",
    ) -> ReferenceSummary:
        return self.routes.select_references(
            route_id, max_separation_m, max_rotation_deg, sharp_turn_threshold, mode=mode
        )

    # ------------------------------------------------------------------ experiences
    def keep_experience(self, route_id: int, run_id: int) -> ExperienceInfo:
        """Keep completed run `run_id` as an experience of route `route_id` (issue 18)."""
        return self.experiences.keep(route_id, run_id)

    def list_experiences(self, route_id: int) -> list[ExperienceInfo]:
        return self.experiences.of_route(route_id)

    def delete_experience(self, route_id: int, experience_id: int) -> ExperienceInfo:
        return self.experiences.delete(route_id, experience_id)

    # ------------------------------------------------------------------ runs
    def start_run(
        self,
        route_id: int,
        method: Method = "zk",
        direction: Direction = "forward",
        to_m: float | None = None,
        experiences: bool | list[int] = True,
    ) -> RunStart:
        """Repeat a route autonomously from where the robot is on it, forward or in reverse,
        with the route's experiences (see `RunController.start`)."""
        self._require_started()
        state = self.control.robot_state
        start = self.runs.start(
            route_id,
            method,
            teach_end=self.teaching.teach_end,
            recent_panorama=self.control.recent_panorama,
            robot_state_xy=None if state is None else (state.x_m, state.y_m),
            direction=direction,
            to_m=to_m,
            experiences=experiences,
        )
        self.teleop.drop("an autonomous run started", brake=False)
        self._publish_status()
        return start

    def localise(self, route_id: int) -> Localised:
        """Where the robot is on route `route_id` (see `RunController.localise`)."""
        self._require_started()
        return self.runs.localise(route_id, self.control.recent_panorama)

    def get_run(self, run_id: int) -> RunInfo:
        return self.runs.get(run_id)

    def stop_run(self, run_id: int) -> RunInfo:
        return self.runs.stop(run_id)

    def list_runs(self, route_id: int | None = None) -> list[RunInfo]:
        return self.runs.list(route_id)

    def wait_run(self, run_id: int, timeout_s: float | None = None) -> RunInfo:
        return self.runs.wait(run_id, timeout_s)

    # ------------------------------------------------------------------ simulator
    def sim_reset(
        self, x_m: float, y_m: float, theta_deg: float, condition: str | None = None
    ) -> None:
        """Place the simulated robot (world frame) and set the lighting condition."""
        sim = self.hardware.sim
        if sim is None:
            raise HardwareUnavailable("sim_reset needs the simulator")
        if not all(math.isfinite(v) for v in (x_m, y_m, theta_deg)):
            raise InvalidRequest("pose values must be finite")
        self.activity.require_idle("reset the simulator")
        self.teleop.drop("the simulator was reset")
        self.gate.stop()
        with self.activity.lock:
            self.activity.require_idle("reset the simulator")
            try:
                sim.reset(Pose2D(x_m, y_m, math.radians(theta_deg)), condition)
            except (KeyError, ValueError) as error:
                raise InvalidRequest(str(error)) from error
            self.control.scene_moved()
            self.teaching.teach_end = None  # the robot moved without its odometry knowing

    def sim_to_route_start(self, route_id: int) -> Pose2D:
        """Simulator only: put the robot where teaching of `route_id` began (its true
        pose then), at rest; the lighting stays. Returns that pose."""
        if self.hardware.sim is None:
            raise HardwareUnavailable("putting the robot somewhere needs the simulator")
        truth = self.route_truth_path(route_id)
        if truth.shape[0] == 0 or not np.all(np.isfinite(truth[0])):
            raise InvalidRequest(f"route {route_id} has no simulator ground truth to return to")
        x, y, theta = (float(v) for v in truth[0])
        self.sim_reset(x, y, math.degrees(theta))
        return Pose2D(x, y, theta)

    def sim_truth(self) -> Pose2D:
        """Ground-truth pose of the simulated robot (`HardwareUnavailable` on real hardware)."""
        sim = self.hardware.sim
        if sim is None:
            raise HardwareUnavailable("ground truth exists only on the simulator")
        return sim.truth()

    # ------------------------------------------------------------------ camera
    def camera_model(self) -> CameraModel:
        return self.control.camera_model()

    def set_camera_model(self, model: CameraModel | None) -> None:
        self.control.set_camera_model(model)

    # ------------------------------------------------------------------ the control tick
    def _on_tick(self, tick: Tick) -> None:
        """Publish what the tick sensed; record a teaching frame or step the run."""
        state, shown = tick.state, tick.panorama
        odom = None if state is None else Pose2D(state.x_m, state.y_m, state.theta_rad)
        self.telemetry.publish_message(lambda: PoseTopic(tick.t_s, odom, tick.truth))
        if shown is not None:
            self.telemetry.publish_message(lambda: PanoramaTopic(shown))
        with self.activity.lock:  # a teleport (`sim_reset`) holds it: the check is exact
            teach, run = self.activity.teach, self.activity.run
            moved = tick.scene_epoch != self.control.scene_epoch
        # sensed before the simulator moved the robot: another place's frame, for nobody
        step = replace(tick, panorama=None) if moved and shown is not None else tick
        panorama = step.panorama
        if teach is not None and panorama is not None and state is not None:
            teach.offer(step.t_s, panorama, state, step.truth)
            self.telemetry.publish_message(lambda: TeachTopic(teach.progress()))
        if run is not None:
            self.runs.tick(step, run)
        self._publish_status()

    def _on_tick_wall(self, wall_s: float) -> None:
        run = self.activity.run
        if run is not None:
            run.tick_wall_s.append(wall_s)

    def _loop_running(self) -> bool:
        return self._started and not self.control.stopping

    def _robot_or_none(self) -> Robot | None:
        return self._hardware.robot if self._started else None

    def _publish_status(self) -> None:
        self.telemetry.publish_message(lambda: StatusTopic(self.status()))
