"""The services facade: one `Runtime` per process, built in the FastAPI lifespan.

The API layer and the viser view talk only to this object. It owns the hardware, the route
store, the teleop dead-man watchdog, the teaching recorder and the autonomous-run loop.
Every failure path leaves the robot stopped.

Threads: public methods may be called from any thread. `start()` runs two daemon threads:

- the control loop, at `ServiceParams.loop_hz` of the hardware clock (simulated time on the
  simulator): read the camera and the robot, unwarp, publish telemetry, record a teaching
  frame or take one navigator step (frame -> core -> command -> driver), and apply the
  safety stops;
- the teleop watchdog (`TeleopGate`, wall clock): brakes the robot when the teleop holder
  has been silent for `deadman_s` (0.35 s), whether or not the API is still alive;

plus the `BackgroundWriter` thread that commits teaching frames and run samples (so disk
latency never stalls steering) and, while idle, a reconnect thread after a lost link.
On the simulator the control loop normally owns simulated time (`ServiceParams.sim_time`
"lockstep", see `server.sim.clock`): each tick advances the world by one camera period.

Safety stops of a run (each recorded with a `StopCode` and a sentence for the operator):
e-stop, localisation lost (the core's `localisation_ok` criterion), camera stale (no new
frame, or the newest older than `camera_stale_s`), robot link lost (`LinkLost` from the
driver), bumper, stall (reported by the robot, or commanded but not moving), sonar obstacle
in the stopping box ahead, operator stop, internal error, shutdown.

Every motion command goes through the `RobotGate` (`self.gate`) and its lock, so a stop or
e-stop issued from another thread can never be overtaken by a command the loop computed just
before; while its E-STOP is latched nothing moves the robot until `release_estop()`.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from core.camera import CameraModel, UnwarpMap, build_unwarp_map
from core.image import unwarp
from core.params import NavParams
from core.selection import TeachingLog
from core.types import Pose2D, Twist
from server.drivers.base import CameraFrame, RobotState
from server.drivers.errors import CameraStale, DriverError, LinkLost
from server.services import references as refs
from server.services.command import RobotGate
from server.services.errors import (
    Conflict,
    HardwareUnavailable,
    InvalidRequest,
    NotFound,
    ServiceError,
)
from server.services.metrics import run_metrics
from server.services.models import (
    Method,
    ReferenceSummary,
    RouteInfo,
    RunInfo,
    RunStart,
    RuntimeStatus,
    StopCode,
    TeachProgress,
    TeachSummary,
)
from server.services.params import ServiceParams
from server.services.recorder import BackgroundWriter
from server.services.run import RunSession
from server.services.run_start import (
    TeachEnd,
    require_camera_at_start,
    require_not_at_teach_end,
)
from server.services.safety import SafetyStop, StallMonitor, check_bumpers, check_sonar
from server.services.teach import TeachSession
from server.services.telemetry import Telemetry
from server.services.teleop import TeleopGate, TeleopLimits
from server.store import RecordNotFound, RouteStore
from server.store.db import RunRecord
from server.store.images import encode_image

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

log = logging.getLogger(__name__)
METHODS: tuple[str, ...] = ("zk", "matsumoto")


class Runtime:
    """The one facade over hardware, store and services.

    Parameters
    ----------
    settings:
        Server settings (hardware kind, routes_db, nav params file).
    hardware:
        Prebuilt hardware (tests, `retrace eval`); default `build_hardware(settings)` at
        `start()`.
    params:
        Services tunables; default `ServiceParams()`.
    nav_params:
        Navigation parameters; default from `settings.nav_params_file`, else the paper's.
    time_scale:
        Simulated seconds per wall second when the runtime builds the simulator itself.
    """

    def __init__(
        self,
        settings: Settings,
        *,
        hardware: Hardware | None = None,
        params: ServiceParams | None = None,
        nav_params: NavParams | None = None,
        time_scale: float = 1.0,
    ) -> None:
        self.settings = settings
        self.params = params if params is not None else ServiceParams()
        if nav_params is None:
            nav_params = (
                NavParams.from_toml(settings.nav_params_file)
                if settings.nav_params_file is not None
                else NavParams()
            )
        self.nav_params = nav_params
        self.telemetry = Telemetry()
        self.store = RouteStore.open_in(settings.routes_db)
        self.writer = BackgroundWriter()
        self._hardware = hardware
        self._time_scale = time_scale
        self._lock = threading.RLock()
        self.gate = RobotGate(self._robot_or_none)
        self._stop_event = threading.Event()
        self._threads: list[threading.Thread] = []
        self._started = False
        self._closed = False
        self._unwarp: UnwarpMap | None = None
        self._camera_model: CameraModel | None = None  # None: read hardware.camera_file
        # live state (guarded by _lock)
        self._teach: TeachSession | None = None
        self._run: RunSession | None = None
        self._run_stop: SafetyStop | None = None
        self._run_meta: dict[str, Any] = {}
        self._finishing: dict[int, tuple[str, str | None, str | None, float]] = {}
        self._stall: StallMonitor | None = None
        self._speed_limit = float(settings.robot.max_speed_mps)
        self.teleop = TeleopGate(
            self.gate,
            TeleopLimits(
                v_mps=self.params.max_teleop_mps,
                w_radps=min(
                    self.params.max_teleop_radps,
                    math.radians(settings.robot.max_turn_rate_dps),
                ),
                deadman_s=self.params.deadman_s,
                holder_idle_s=self.params.holder_idle_s,
            ),
            refusal=self._teleop_refusal,
            speed_limit=lambda: self._speed_limit,
            on_stop=self._note_stop,
        )
        self._last_stop_reason: str | None = None
        self._robot_state: RobotState | None = None
        self._panorama: tuple[float, NDArray[np.uint8]] | None = None  # (clock s, newest)
        self._scene_epoch = 0  # +1 at each simulator teleport: older frames show another place
        self._teach_end: TeachEnd | None = None
        self._link_ok = False
        self._camera_fps = 0.0
        self._last_frame_seq: int | None = None
        self._last_frame_t: float | None = None
        self._last_new_frame_t: float | None = None
        self._last_reconnect = time.monotonic()
        self._reconnect_thread: threading.Thread | None = None
        self.loop_errors = 0

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Open the hardware and start the control loop and the dead-man watchdog."""
        with self._lock:
            if self._started:
                return
            if self._closed:
                raise ServiceError("runtime is closed")
            if self._hardware is None:
                from server.services.hardware import build_hardware

                self._hardware = build_hardware(self.settings, time_scale=self._time_scale)
            try:
                self._hardware.open()
            except DriverError as error:
                raise HardwareUnavailable(f"cannot open the hardware: {error}") from error
            self._started = True
        self.writer.start()
        self.teleop.start()
        thread = threading.Thread(target=self._control_loop, name="retrace-control", daemon=True)
        thread.start()
        self._threads.append(thread)

    def close(self) -> None:
        """Stop any run or teaching, stop the robot, close hardware and store. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop_event.set()
        self.teleop.close()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._wait_for_finishing_runs()
        if self._reconnect_thread is not None:
            self._reconnect_thread.join(timeout=5.0)
        if self._run is not None:
            self._finish_run(SafetyStop(StopCode.SHUTDOWN, "the server shut down"))
        with self._lock:
            self._teach = None  # the route stays incomplete: teaching was never stopped
        if self._hardware is not None:
            self._safe_stop()
            with contextlib.suppress(Exception):
                self._hardware.close()
        self.writer.close()
        self.store.close()

    def _wait_for_finishing_runs(self, max_s: float = 600.0) -> None:
        """A run the control loop has just ended may still be flushing its recording
        (`_finish_run`, which waits while the writer makes progress); closing the store
        under it would lose the run's final record. `max_s` is a last-resort bound."""
        deadline = time.monotonic() + max_s
        while time.monotonic() < deadline:
            with self._lock:
                finishing = bool(self._finishing)
            if not finishing or not any(t.is_alive() for t in self._threads):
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
        if self._hardware is None or not self._started:
            raise HardwareUnavailable("the runtime has not been started")
        return self._hardware

    @property
    def clock_now(self) -> float:
        """Runtime-clock seconds (simulated time on the simulator)."""
        return self.hardware.clock.now()

    # ------------------------------------------------------------------ status
    def mode(self) -> str:
        with self._lock:
            if self._run is not None:
                return "repeating"
            if self._teach is not None:
                return "teaching"
            return "idle"

    def status(self) -> RuntimeStatus:
        with self._lock:
            out = self._run.last_output if self._run is not None else None
            conf = None if out is None else float(out.diagnostics.concentration)
            hw = self._hardware
            estop = self.gate.estop_state
            return RuntimeStatus(
                hardware="sim" if self.settings.hardware == "sim" else "p3at",
                mode=self.mode(),  # type: ignore[arg-type]
                robot=self._robot_state,
                link_ok=self._link_ok,
                camera_fps=self._camera_fps,
                localisation_confidence=conf,
                last_stop_reason=self._last_stop_reason,
                teleop_holder=self.teleop.holder,
                speed_limit_mps=self._speed_limit,
                teaching_route_id=None if self._teach is None else self._teach.route_id,
                active_run_id=None if self._run is None else self._run.run_id,
                sim_time_s=(
                    hw.clock.now()
                    if hw is not None and hw.sim is not None and self._started
                    else None
                ),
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
        # while `_lock` may wait for store work
        latched = self.gate.latch(stop.reason)
        with self._lock:
            self._last_stop_reason = latched.reason
            if self._run is not None and self._run_stop is None:
                self._run_stop = SafetyStop(StopCode.ESTOP, reason)
        self.teleop.drop(stop.reason)
        self.teleop.broadcast({"type": "estop", "detail": stop.reason})
        self._wait_run_finished(1.0)
        self._publish_status()

    def release_estop(self) -> None:
        """Release a latched E-STOP; the robot stays at rest until it is commanded."""
        self.gate.release()
        self.teleop.broadcast({"type": "estop_released"})
        self._publish_status()

    def _teleop_refusal(self) -> str | None:
        # no lock: called under the gate's lock, which must never wait for store work
        if self._run is not None:
            return "an autonomous run is active; stop it before driving by hand"
        return None

    def _note_stop(self, reason: str) -> None:
        with self._lock:
            self._last_stop_reason = reason
        self._publish_status()

    def set_speed_limit(self, mps: float) -> None:
        """Cap the autonomous and teleop speed (m/s, > 0)."""
        if not (math.isfinite(mps) and mps > 0):
            raise InvalidRequest(f"speed limit must be a positive number, got {mps!r}")
        with self._lock:
            self._speed_limit = min(float(mps), float(self.settings.robot.max_speed_mps))

    # ------------------------------------------------------------------ teaching
    def teach_start(self, name: str) -> int:
        """Start recording a new route; returns its id. `Conflict` if busy."""
        hw = self.hardware
        with self._lock:
            if self._run is not None or self._teach is not None:
                raise Conflict(f"cannot start teaching while {self.mode()}")
            world = self.settings.sim.world if hw.sim is not None else None
            condition = hw.sim.condition if hw.sim is not None else None
            try:
                route_id = self.store.create_route(name, world=world, condition=condition)
            except ValueError as error:
                raise InvalidRequest(str(error)) from error
            self._teach = TeachSession(
                self.store,
                route_id,
                name.strip(),
                hw.clock.now(),
                self.params,
                submit=self.writer.submit,
            )
        self._publish_status()
        return route_id

    def teach_stop(self) -> TeachSummary:
        """Finish teaching: the route is marked complete. `Conflict` if not teaching.

        A route shorter than `ServiceParams.min_route_m` is not saved as a route (it could
        not be run): teaching ends, its frames stay as an incomplete route, and
        `InvalidRequest` says so.
        """
        with self._lock:
            teach = self._teach
            if teach is None:
                raise Conflict("not teaching")
            self._teach = None
        teach.close()  # a frame the control loop offers right now is dropped, not written late
        self.writer.flush()
        with self._lock:
            state = self._robot_state
            short = self.store.route(teach.route_id)
            if short.length_m < self.params.min_route_m:
                self._publish_status()
                raise InvalidRequest(
                    f"not saved as a route: only {short.length_m:.2f} m were taught (at least "
                    f"{self.params.min_route_m:g} m are needed); its {short.frames} frames are "
                    f"kept as incomplete route {short.id}, which you may delete"
                )
            record = self.store.finish_route(teach.route_id)
            if state is not None:
                x0, y0 = (float(v) for v in self.route_path(record.id)[0, :2])
                self._teach_end = TeachEnd(
                    record.id, state.x_m, state.y_m, record.length_m, x0, y0
                )
        self._publish_status()
        return TeachSummary(route_id=record.id, length_m=record.length_m, frames=record.frames)

    def teach_progress(self) -> TeachProgress | None:
        """Live counters, or None when not teaching."""
        with self._lock:
            return None if self._teach is None else self._teach.progress()

    # ------------------------------------------------------------------ routes
    def list_routes(self) -> list[RouteInfo]:
        return [self._route_info(r.id) for r in self.store.routes()]

    def get_route(self, route_id: int) -> RouteInfo:
        return self._route_info(route_id)

    def route_path(self, route_id: int) -> NDArray[np.float64]:
        """The taught odometry path, `(N, 3)` x_m, y_m, theta_rad (for display)."""
        try:
            return self.store.teach_frames(route_id, images=False).poses
        except RecordNotFound as error:
            raise NotFound(str(error)) from error

    def route_truth_path(self, route_id: int) -> NDArray[np.float64]:
        """Simulator only: the taught true path `(N, 3)` (NaN rows on real hardware)."""
        try:
            return self.store.teach_frames(route_id, images=False).truth
        except RecordNotFound as error:
            raise NotFound(str(error)) from error

    def rename_route(self, route_id: int, name: str) -> RouteInfo:
        try:
            self.store.rename_route(route_id, name)
        except RecordNotFound as error:
            raise NotFound(str(error)) from error
        except ValueError as error:
            raise InvalidRequest(str(error)) from error
        return self._route_info(route_id)

    def delete_route(self, route_id: int) -> None:
        """Delete a route with its frames, reference sets and runs. `Conflict` if in use."""
        with self._lock:
            if self._teach is not None and self._teach.route_id == route_id:
                raise Conflict("the route is being taught")
            if self._run is not None and self._run.route_id == route_id:
                raise Conflict("the route is being repeated")
            try:
                self.store.delete_route(route_id)
            except RecordNotFound as error:
                raise NotFound(str(error)) from error

    def route_thumbnail(self, route_id: int) -> bytes:
        """A PNG of the route's first panorama."""
        try:
            self.store.route(route_id)
            return encode_image(self.store.teach_image(route_id, 0), "png")
        except RecordNotFound as error:
            raise NotFound(str(error)) from error

    def _route_info(self, route_id: int) -> RouteInfo:
        try:
            rec = self.store.route(route_id)
        except RecordNotFound as error:
            raise NotFound(str(error)) from error
        ref = self.store.latest_reference_set(route_id)
        return RouteInfo(
            id=rec.id,
            name=rec.name,
            created_unix_s=rec.created_unix_s,
            complete=rec.complete,
            frames=rec.frames,
            length_m=rec.length_m,
            reference_set_id=None if ref is None else ref.id,
            reference_count=None if ref is None else ref.count,
            reference_bytes=None if ref is None else ref.bytes,
            world=rec.world,
        )

    # ------------------------------------------------------------------ references
    def select_references(
        self,
        route_id: int,
        max_separation_m: float | None = None,
        max_rotation_deg: float | None = None,
        sharp_turn_threshold: float | None = None,
    ) -> ReferenceSummary:
        """Run the core's reference selection on the stored teaching frames; store the set.

        `sharp_turn_threshold` is the curvature threshold in deg of heading per metre
        (`core.params.SelectionParams.sharp_turn_deg_per_m`); None keeps the default.
        """
        with self._lock:
            if self._teach is not None and self._teach.route_id == route_id:
                raise Conflict("the route is still being taught")
        sel = refs.selection_params(
            self.nav_params.selection, max_separation_m, max_rotation_deg, sharp_turn_threshold
        )
        return refs.select_and_store(
            self.store, route_id, self.nav_params, sel, codec=self.params.reference_codec
        )

    # ------------------------------------------------------------------ runs
    def start_run(self, route_id: int, method: Method = "zk") -> RunStart:
        """Repeat a route autonomously from its start, where the robot must stand.

        Uses the route's newest reference set (selected with default parameters if none,
        which the result's `notice` says). Raises `NotAtStart` (a `Conflict`, with a hint)
        when the camera image does not match the route's start, or the robot has not moved
        since teaching ended there.
        """
        if method not in METHODS:
            raise InvalidRequest(f"method must be one of {', '.join(METHODS)}, got {method!r}")
        hw = self.hardware
        if self.gate.latched:
            raise Conflict("the E-STOP is latched: release it before starting a run")
        with self._lock:
            if self._run is not None or self._teach is not None:
                raise Conflict(f"cannot start a run while {self.mode()}")
            try:
                record = self.store.route(route_id)
            except RecordNotFound as error:
                raise NotFound(str(error)) from error
            if not record.complete:
                raise Conflict(
                    f"route {route_id} is incomplete (its teaching was cut short or never "
                    "stopped): teach it again"
                )
            state, teach_end = self._robot_state, self._teach_end
        if state is not None:
            sim = hw.sim is not None
            require_not_at_teach_end(route_id, (state.x_m, state.y_m), teach_end, sim=sim)
        ref = self.store.latest_reference_set(route_id)
        ref_id = self.select_references(route_id).reference_set_id if ref is None else ref.id
        notice = None
        if ref is None:
            notice = (
                "the route had no references: selected them with the defaults "
                f"({self.nav_params.selection.max_separation_m:g} m, "
                f"{self.nav_params.selection.max_rotation_deg:g} deg)"
            )
        route = refs.load_route(self.store, ref_id)
        params = self.nav_params.with_method(method)
        from core.navigator import Navigator  # lazy: the navigator pulls in the whole core

        try:
            navigator = Navigator(route, params)
        except ValueError as error:
            raise InvalidRequest(f"cannot navigate this route: {error}") from error
        try:
            state0 = hw.robot.state()
        except DriverError as error:
            raise HardwareUnavailable(f"robot not available: {error}") from error
        panorama = self._recent_panorama()
        require_camera_at_start(route_id, route, panorama, params, sim=hw.sim is not None)
        t0 = hw.clock.now()
        info: dict[str, Any] = {
            "hardware": hw.kind,
            "start_distance_m": 0.0,
            "started_clock_s": t0,
            "service_params": self.params.to_dict(),
        }
        condition = None
        if hw.sim is not None:
            truth = hw.sim.truth()
            info["start_truth"] = [truth.x_m, truth.y_m, truth.theta_rad]
            condition = hw.sim.condition
        with self._lock:
            if self._run is not None or self._teach is not None:
                raise Conflict(f"cannot start a run while {self.mode()}")
            if self.gate.latched:  # pressed while this run was being prepared
                raise Conflict("the E-STOP is latched: release it before starting a run")
            self._last_stop_reason = None
            run_id = self.store.create_run(
                route_id,
                ref_id,
                method=method,
                params=params.to_dict(),
                condition=condition,
                info=info,
            )
            self._run = RunSession(
                store=self.store,
                run_id=run_id,
                route_id=route_id,
                route=route,
                navigator=navigator,
                params=self.params,
                started_s=t0,
                start_state=state0,
                submit=self.writer.submit,
            )
            self._run_stop = None
            self._stall = StallMonitor(self.params)
            self._run_meta = {"method": method, "condition": condition}
        self.teleop.drop("an autonomous run started", brake=False)
        self._publish_status()
        return RunStart(run_id=run_id, references_selected=ref is None, notice=notice)

    def _recent_panorama(self, wait_s: float = 2.0) -> NDArray[np.uint8]:
        """The newest panorama, waiting up to `wait_s` (wall clock) for one no older than
        `camera_stale_s` (e.g. just after the simulator moved the robot)."""
        deadline = time.monotonic() + wait_s
        while True:
            with self._lock:
                latest = self._panorama
            if latest is not None and self.clock_now - latest[0] <= self.params.camera_stale_s:
                return latest[1]
            if time.monotonic() >= deadline:
                raise HardwareUnavailable("no recent camera image to check the start against")
            time.sleep(0.02)

    def get_run(self, run_id: int) -> RunInfo:
        try:
            rec = self.store.run(run_id)
        except RecordNotFound as error:
            raise NotFound(str(error)) from error
        return self._run_info(rec)

    def stop_run(self, run_id: int) -> RunInfo:
        """Stop a run (the robot stops); a finished run is returned unchanged."""
        with self.gate.lock:
            with self._lock:
                active = self._run is not None and self._run.run_id == run_id
                if active and self._run_stop is None:
                    self._run_stop = SafetyStop(StopCode.OPERATOR, "")
            if active:
                self._safe_stop()
        if active:
            self._wait_run_finished(5.0)
        return self.get_run(run_id)

    def list_runs(self, route_id: int | None = None) -> list[RunInfo]:
        return [self._run_info(r) for r in self.store.runs(route_id)]

    def wait_run(self, run_id: int, timeout_s: float | None = None) -> RunInfo:
        """Block until the run has ended and its recording is complete in the store (or
        wall-clock `timeout_s`); returns its `RunInfo`."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            info = self.get_run(run_id)
            with self._lock:
                flushing = run_id in self._finishing
            if info.state != "running" and not flushing:
                return info
            if deadline is not None and time.monotonic() >= deadline:
                return info
            time.sleep(0.05)

    def _run_info(self, rec: RunRecord) -> RunInfo:
        progress = rec.progress
        metrics = rec.metrics
        state, code, reason = rec.state, rec.stop_code, rec.stop_reason
        with self._lock:
            run = self._run
            if run is not None and run.run_id == rec.id and rec.state == "running":
                progress = run.progress
                metrics = {"loop_hz": _round(run.loop_hz()), "frames": run.seq}
            finishing = self._finishing.get(rec.id) if rec.state == "running" else None
            if finishing is not None:  # finished; its recording is still being flushed
                state, code, reason, progress = finishing
        if state == "completed":
            progress = 1.0  # the navigator declares the end a little before the last state
        return RunInfo(
            id=rec.id,
            route_id=rec.route_id,
            method=rec.method,  # type: ignore[arg-type]
            state=state,  # type: ignore[arg-type]
            progress=progress,
            stop_reason=reason,
            stop_code=code,
            metrics=metrics,
            started_unix_s=rec.started_unix_s,
            frames=rec.frames,
            condition=rec.condition,
        )

    def _wait_run_finished(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if self._run is None:
                    return
            if not self._started or self._stop_event.is_set():
                return
            time.sleep(0.01)

    # ------------------------------------------------------------------ simulator
    def sim_reset(
        self, x_m: float, y_m: float, theta_deg: float, condition: str | None = None
    ) -> None:
        """Place the simulated robot (world frame) and set the lighting condition."""
        hw = self.hardware
        if hw.sim is None:
            raise HardwareUnavailable("sim_reset needs the simulator")
        if not all(math.isfinite(v) for v in (x_m, y_m, theta_deg)):
            raise InvalidRequest("pose values must be finite")
        with self._lock:
            if self._run is not None or self._teach is not None:
                raise Conflict(f"cannot reset the simulator while {self.mode()}")
        self.teleop.drop("the simulator was reset")
        self._safe_stop()
        with self._lock:
            try:
                hw.sim.reset(Pose2D(x_m, y_m, math.radians(theta_deg)), condition)
            except (KeyError, ValueError) as error:
                raise InvalidRequest(str(error)) from error
            self._last_frame_seq = None
            self._panorama = None
            self._scene_epoch += 1
            self._teach_end = None  # the robot moved without its odometry knowing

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
        hw = self.hardware
        if hw.sim is None:
            raise HardwareUnavailable("ground truth exists only on the simulator")
        return hw.sim.truth()

    # ------------------------------------------------------------------ threads
    def _control_loop(self) -> None:
        hw = self.hardware
        clock = hw.clock
        sim = hw.sim if self.params.sim_time == "lockstep" else None
        waiter = getattr(hw.robot, "wait_for_state", None)
        if sim is not None:
            sim.begin_lockstep()
        next_t = clock.now()
        try:
            while not self._stop_event.is_set():
                with self._lock:
                    busy = self._run is not None or self._teach is not None
                period = 1.0 / (self.params.loop_hz if busy else self.params.idle_hz)
                wall0 = time.perf_counter()
                if sim is not None:
                    # Lockstep: move the world on by one camera period, then pair the frame
                    # with the status packet the robot sent for this instant.
                    prev = self._robot_state.stamp_s if self._robot_state is not None else None
                    sim.step_to(clock.now() + period)
                    if waiter is not None and prev is not None:
                        with contextlib.suppress(DriverError):
                            waiter(newer_than=prev, timeout_s=0.5)
                tick0 = time.perf_counter()
                try:
                    self._tick()
                except Exception:
                    self.loop_errors += 1
                    log.exception("control loop error")
                    self._safe_stop()
                tick_wall = time.perf_counter() - tick0
                with self._lock:
                    if self._run is not None:
                        self._run.tick_wall_s.append(tick_wall)
                if sim is not None:
                    # pace to at most time_scale x real time
                    wait_wall = period / clock.time_scale - (time.perf_counter() - wall0)
                else:
                    next_t += period
                    now = clock.now()
                    if next_t < now:  # fell behind: do not try to catch up
                        next_t = now
                    wait_wall = (next_t - now) / clock.time_scale
                if wait_wall > 0:
                    self._stop_event.wait(wait_wall)
        finally:
            if sim is not None:
                sim.end_lockstep()

    def _tick(self) -> None:
        hw = self.hardware
        t = hw.clock.now()
        epoch = self._scene_epoch  # read before the camera: a teleport after it voids the frame
        frame: CameraFrame | None = None
        camera_error: str | None = None
        try:
            frame = hw.camera.read()
        except CameraStale as error:
            camera_error = f"camera stale: {error}"
        except DriverError as error:
            camera_error = f"camera error: {error}"
        state: RobotState | None = None
        link_error: str | None = None
        try:
            state = hw.robot.state()
        except LinkLost as error:
            link_error = str(error) or "no status from the robot"
        except DriverError as error:
            link_error = f"{type(error).__name__}: {error}"
        if link_error is not None:
            self._maybe_reconnect()
        truth = hw.sim.truth() if hw.sim is not None else None
        new_frame = False
        if frame is not None:
            new_frame = frame.sequence != self._last_frame_seq
            if new_frame:
                if self._last_new_frame_t is not None and t > self._last_new_frame_t:
                    fps = 1.0 / (t - self._last_new_frame_t)
                    self._camera_fps = (
                        fps if self._camera_fps == 0 else (0.8 * self._camera_fps + 0.2 * fps)
                    )
                self._last_new_frame_t = t
                self._last_frame_seq = frame.sequence
        with self._lock:
            self._robot_state = state
            self._link_ok = link_error is None
        panorama = self._unwarp_frame(frame.image) if frame is not None and new_frame else None
        if panorama is not None:
            with self._lock:
                if self._scene_epoch == epoch:
                    self._panorama = (t, panorama)
        self._publish("pose", lambda: _pose_payload(t, state, truth))
        if panorama is not None:
            self.telemetry.publish("panorama", panorama)
        with self._lock:
            teach, run = self._teach, self._run
        if teach is not None and panorama is not None and state is not None:
            teach.offer(t, panorama, state, truth)
            self._publish("teach", lambda: asdict(teach.progress()))
        if run is not None:
            self._run_tick(t, run, frame, panorama, state, truth, camera_error, link_error)
        self._publish_status()

    def _run_tick(
        self,
        t: float,
        run: RunSession,
        frame: CameraFrame | None,
        panorama: NDArray[np.uint8] | None,
        state: RobotState | None,
        truth: Pose2D | None,
        camera_error: str | None,
        link_error: str | None,
    ) -> None:
        p = self.params
        with self._lock:
            stop = self._run_stop
        if stop is None and link_error is not None:
            stop = SafetyStop(StopCode.LINK_LOST, link_error)
        if stop is None and camera_error is not None:
            stop = SafetyStop(StopCode.CAMERA_STALE, camera_error)
        if stop is None and frame is not None:
            age = t - frame.stamp_s
            since_new = t - (self._last_new_frame_t if self._last_new_frame_t is not None else t)
            if age > p.camera_stale_s or since_new > p.camera_stale_s:
                stop = SafetyStop(
                    StopCode.CAMERA_STALE, f"newest frame is {max(age, since_new):.2f} s old"
                )
        if stop is None and state is not None:
            stop = check_bumpers(state) or check_sonar(state, p)
            if stop is None and self._stall is not None:
                stop = self._stall.update(t, state, run.last_sent.v_mps)
        if stop is None and state is not None and panorama is None:
            return  # no new frame yet: keep the last command (camera-stale check above)
        if stop is None and state is not None and panorama is not None:
            try:
                decision = run.step(t, panorama, state, truth, self._speed_limit)
            except Exception as error:
                log.exception("navigation step failed")
                stop = SafetyStop(StopCode.ERROR, f"{type(error).__name__}: {error}")
            else:
                self._publish_nav(t, run)  # before a finish publishes the run's final state
                if decision.finish is None:
                    with self.gate.lock:
                        with self._lock:
                            cancelled = (
                                self._run_stop is not None
                                or self._run is not run
                                or self.gate.latched
                            )
                        if not cancelled:
                            self._send(decision.send)
                elif decision.finish == "completed":
                    self._finish_run(None)
                elif isinstance(decision.finish, SafetyStop):
                    stop = decision.finish
        if stop is not None:
            self._finish_run(stop)

    def _finish_run(self, stop: SafetyStop | None) -> None:
        """Stop the robot and close the active run (completed when `stop` is None)."""
        with self.gate.lock:
            if stop is not None and stop.code in (StopCode.ESTOP,):
                self.gate.brake()
            else:
                self._safe_stop()
            with self._lock:
                run = self._run
                if run is None:
                    return
                self._run = None
                self._run_stop = None
                self._stall = None
                self._last_stop_reason = (
                    "completed: reached the end of the route" if stop is None else stop.reason
                )
                # visible at once through get_run while the recording is flushed
                self._finishing[run.run_id] = (
                    "completed" if stop is None else "stopped",
                    None if stop is None else stop.code.value,
                    None if stop is None else stop.reason,
                    run.progress,
                )
        self.writer.flush()
        try:
            metrics = self._metrics(run, completed=stop is None)
        except Exception:
            log.exception("run metrics failed")
            metrics = {"completed": stop is None}
        self.store.finish_run(
            run.run_id,
            state="completed" if stop is None else "stopped",
            stop_code=None if stop is None else stop.code.value,
            stop_reason=None if stop is None else stop.reason,
            metrics=metrics,
        )
        with self._lock:
            self._finishing.pop(run.run_id, None)
        self._publish("run", lambda: asdict(self.get_run(run.run_id)))
        self._publish_status()

    def _metrics(self, run: RunSession, *, completed: bool) -> dict[str, Any]:
        ticks = np.asarray(run.tick_wall_s[1:] or [math.nan]) * 1000.0
        base: dict[str, Any] = {
            "completed": completed,
            "loop_hz": _round(run.loop_hz()),
            "tick_ms": {
                "avg": _round(float(np.mean(ticks)), 2),
                "p95": _round(float(np.percentile(ticks, 95)), 2),
                "max": _round(float(np.max(ticks)), 2),
            },
            "frames": run.seq,
            "duration_s": _round(run.duration_s),
            "progress": _round(run.progress),
        }
        trace = run.trace
        if not trace.truth:
            return base
        frames = self.store.teach_frames(run.route_id, images=False)
        log_ = TeachingLog(
            panoramas=np.zeros((len(frames), 1, 1), dtype=np.uint8),
            poses=frames.poses,
            wheels=frames.wheels,
            stamps=frames.stamps_s,
        )
        d0 = float(run.route.profile_distance_m[0])
        teach_d = log_.distances_m() + d0  # route distance axis (0 at the first reference)
        gt = run_metrics(
            teach_truth=frames.truth,
            teach_distance_m=teach_d,
            run_truth=np.asarray(trace.truth, dtype=np.float64),
            run_distance_m=np.asarray(trace.distance_m, dtype=np.float64),
            completed=completed,
            spacing_m=self.params.waypoint_spacing_m,
            settle_m=self.params.waypoint_settle_m,
        )
        return {**gt, **base}

    # ------------------------------------------------------------------ helpers
    def _maybe_reconnect(self) -> None:
        """While idle, try to re-open a lost robot link every `reconnect_s` (wall clock).

        Runs in its own thread (the handshake needs the simulator's clock, which the
        control loop drives, to move on). Never while teaching or repeating: a reconnect
        restarts the robot's odometry frame.
        """
        now = time.monotonic()
        with self._lock:
            if self._run is not None or self._teach is not None:
                return
            if now - self._last_reconnect < self.params.reconnect_s:
                return
            if self._reconnect_thread is not None and self._reconnect_thread.is_alive():
                return
            self._last_reconnect = now
        reconnect = getattr(self.hardware.robot, "reconnect", None)
        if reconnect is None:
            return

        def attempt() -> None:
            try:
                reconnect()
                log.info("robot link re-established")
            except Exception as error:
                log.warning("robot reconnect failed: %s", error)

        thread = threading.Thread(target=attempt, name="retrace-reconnect", daemon=True)
        self._reconnect_thread = thread
        thread.start()

    def camera_model(self) -> CameraModel:
        """The camera model frames are unwarped with (set one with `set_camera_model`)."""
        return self._camera_model or CameraModel.from_toml(self.hardware.camera_file)

    def set_camera_model(self, model: CameraModel | None) -> None:
        """Unwarp with `model` from the next frame on (None: `hardware.camera_file` again)."""
        self._camera_model = model
        self._unwarp = None

    def _unwarp_frame(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        umap = self._unwarp
        if umap is None or umap.raw_shape != image.shape[:2]:
            umap = self._unwarp = build_unwarp_map(self.camera_model(), image.shape)
        return unwarp(image, umap)

    def _send(self, twist: Twist) -> None:
        self.gate.send(twist.v_mps, twist.omega_radps)

    def _safe_stop(self) -> None:
        """Command zero velocity; never raises."""
        self.gate.stop()

    def _robot_or_none(self) -> Any:
        hw = self._hardware
        return hw.robot if hw is not None and self._started else None

    def _publish(self, topic: str, build: Callable[[], Any]) -> None:
        try:
            self.telemetry.publish(topic, build())
        except Exception:
            self.telemetry.errors += 1
            log.debug("telemetry payload for %r failed", topic, exc_info=True)

    def _publish_status(self) -> None:
        self._publish("status", lambda: _status_payload(self.status()))

    def _publish_nav(self, t: float, run: RunSession) -> None:
        out = run.last_output
        if out is None:
            return
        d = out.diagnostics
        self._publish(
            "nav",
            lambda: {
                "t_s": t,
                "run_id": run.run_id,
                "progress": float(out.progress),
                "distance_m": float(d.distance_m),
                "localisation_ok": bool(out.localisation_ok),
                "at_end": bool(out.at_end),
                "command": {"v_mps": out.command.v_mps, "omega_radps": out.command.omega_radps},
                "sent": {"v_mps": run.last_sent.v_mps, "omega_radps": run.last_sent.omega_radps},
                "diagnostics": d,
            },
        )
        try:
            a, b = int(d.ref_a), int(d.ref_b)
            strips = run.route.strips
            self.telemetry.publish(
                "references", {"a": strips[a], "b": strips[b], "index_a": a, "index_b": b}
            )
        except Exception:
            self.telemetry.errors += 1
        self._publish(
            "run",
            lambda: {
                "id": run.run_id,
                "route_id": run.route_id,
                "state": "running",
                "progress": run.progress,
                "frames": run.seq,
            },
        )


def _round(value: float, digits: int = 3) -> float | None:
    return None if not math.isfinite(value) else round(value, digits)


def _pose_payload(t: float, state: RobotState | None, truth: Pose2D | None) -> dict[str, Any]:
    return {
        "t_s": t,
        "odom": None
        if state is None
        else {"x_m": state.x_m, "y_m": state.y_m, "theta_rad": state.theta_rad},
        "truth": None
        if truth is None
        else {"x_m": truth.x_m, "y_m": truth.y_m, "theta_rad": truth.theta_rad},
    }


def _status_payload(status: RuntimeStatus) -> dict[str, Any]:
    out = asdict(status)
    if status.robot is not None:
        out["robot"]["sonar_m"] = list(status.robot.sonar_m)
    return out
