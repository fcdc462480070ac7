"""`RunController`: start, step, stop and finish autonomous runs.

A run starts where the robot is found on the route (the camera image localised along it,
facing along it, not at its end nor where teaching of the route just ended), with the
route's newest reference set. Each
control tick with a run active goes through `tick`: the stop rules before the navigator
(`check_stops`), one navigator step on a new frame (`RunSession.step`, whose `decide` makes
the route-end, localisation and speed decisions), then the command through the `RobotGate`
unless the run was cancelled meanwhile. `finish` stops the robot, records the outcome and
the ground-truth metrics (simulator) and publishes the final state.

Every motion command goes through the gate's lock, so a stop or e-stop from another thread
can never be overtaken by a command computed just before it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core.global_localisation import Direction, Localisation
from core.lateral_check import LateralCheck, check_lateral
from core.params import NavParams
from core.reverse import DIRECTIONS, reverse_distance_m
from server.drivers.base import SonarPose
from server.drivers.errors import DriverError
from server.services.activity import Activity
from server.services.command import RobotGate
from server.services.control import Tick
from server.services.errors import (
    Conflict,
    HardwareUnavailable,
    InvalidRequest,
    NotAtStart,
    NotFound,
)
from server.services.experiences import close_experiences, load_experiences
from server.services.metrics import run_errors
from server.services.models import Localised, Method, RunInfo, RunStart, StopCode
from server.services.params import ServiceParams
from server.services.ports import Hardware
from server.services.recorder import BackgroundWriter
from server.services.routes import RouteCatalog
from server.services.run import RunSession, check_stops
from server.services.run_start import (
    RouteLocaliser,
    TeachEnd,
    plan_start,
    require_not_at_teach_end,
    run_end_m,
)
from server.services.safety import SafetyStop, StallMonitor
from server.services.sim_preset import preset_notice
from server.services.telemetry import Telemetry
from server.services.topics import NavTopic, ReferencesTopic, RunTopic
from server.store import RecordNotFound, RouteStore
from server.store.db import RunRecord

log = logging.getLogger(__name__)
METHODS: tuple[str, ...] = ("zk", "matsumoto")
#: How a finished run is shown while its recording is flushed: state, code, reason, progress.
Finishing = tuple[str, str | None, str | None, float]


class RunController:
    """Autonomous runs (see the module docstring).

    Parameters
    ----------
    store, activity, hardware, gate, writer, telemetry:
        The shared parts: the route store, what the robot is doing, the hardware, the one
        door to the robot, the background writer of run samples, the telemetry hub.
    routes:
        The route catalog (reference sets).
    params, nav_params:
        Services and navigation parameters.
    speed_limit:
        The operator's current speed cap (m/s).
    loop_running:
        Whether the control loop still runs (waiting for a run to end is pointless if not).
    on_stop_reason:
        Records the operator-facing reason a run ended (the runtime's status line).
    on_change:
        Called after a run started or ended (the runtime publishes its status).
    """

    def __init__(
        self,
        store: RouteStore,
        activity: Activity,
        hardware: Hardware,
        gate: RobotGate,
        writer: BackgroundWriter,
        telemetry: Telemetry,
        routes: RouteCatalog,
        params: ServiceParams,
        nav_params: NavParams,
        *,
        speed_limit: Callable[[], float],
        loop_running: Callable[[], bool],
        on_stop_reason: Callable[[str | None], None],
        on_change: Callable[[], None],
    ) -> None:
        self.store = store
        self._activity = activity
        self.hardware = hardware
        self.gate = gate
        self._writer = writer
        self.telemetry = telemetry
        self._routes = routes
        self.params = params
        self.nav_params = nav_params
        self._speed_limit = speed_limit
        self._loop_running = loop_running
        self._on_stop_reason = on_stop_reason
        self._on_change = on_change
        self._lock = threading.Lock()  # the fields below; never held across store work
        self._requested: SafetyStop | None = None
        self._ending = False  # the active run is being finished: send nothing more
        self._finishing: dict[int, Finishing] = {}
        self._stall: StallMonitor | None = None
        self._sonars: tuple[SonarPose, ...] = ()
        self._started_info: RunInfo | None = None  # the active run as it started
        self.localiser = RouteLocaliser()

    # ------------------------------------------------------------------ start
    def start(
        self,
        route_id: int,
        method: Method,
        *,
        teach_end: TeachEnd | None,
        recent_panorama: Callable[[], NDArray[np.uint8]],
        robot_state_xy: tuple[float, float] | None,
        direction: Direction = "forward",
        to_m: float | None = None,
        experiences: bool | list[int] = True,
    ) -> RunStart:
        """Repeat a route autonomously from where the robot stands on it, forward or in
        reverse (`core.reverse`: back towards the start, driving forwards).

        Uses the route's newest reference set (selected with default parameters if none,
        which the result's `notice` says). The camera image is localised along the route
        first (`server.services.run_start`); the run starts there, the orientation filter
        from the measured heading; a robot facing the other way or turned more than 30 deg
        turns on the spot first (`server.services.run_start.plan_start`). Raises
        `NotAtStart` (a `Conflict`, with a hint) when the robot is not on the route, is at
        the end it would drive to, or (forward) has not moved since teaching ended there.
        `to_m` (m along the route as taught) ends the run there instead of at the end it
        drives to (a mission's leg); it must lie ahead of the robot (`Conflict`).
        `experiences` (issue 18): True navigates with every experience of the route on its
        reference set, False with the teaching alone, a list with those ids only; a reverse
        run uses none (`InvalidRequest` when a list is given for one).
        """
        if method not in METHODS:
            raise InvalidRequest(f"method must be one of {', '.join(METHODS)}, got {method!r}")
        if direction not in DIRECTIONS:
            raise InvalidRequest(
                f"direction must be one of {', '.join(DIRECTIONS)}, got {direction!r}"
            )
        hw = self.hardware
        sim = hw.sim is not None
        if self.gate.latched:
            raise Conflict("the E-STOP is latched: release it before starting a run")
        self._activity.require_idle("start a run")
        record = self._routes.record(route_id)
        if not record.complete:
            raise Conflict(
                f"route {route_id} is incomplete (its teaching was cut short or never "
                "stopped): teach it again"
            )
        if robot_state_xy is not None and direction == "forward":
            require_not_at_teach_end(route_id, robot_state_xy, teach_end, sim=sim)
        ref_id, ref_notice = self._routes.references_for_run(route_id)
        preset = preset_notice(
            record.world, record.info, hw.sim.realism_name if hw.sim is not None else None
        )
        notice = "; ".join(n for n in (ref_notice, preset) if n) or None
        route = self._routes.load(ref_id)  # localised on: the direction is found there
        run_route = route if direction == "forward" else self._routes.load(ref_id, direction)
        params = self.nav_params.with_method(method)
        from core.navigator import Navigator  # lazy: the navigator pulls in the whole core

        if direction == "reverse" and isinstance(experiences, list) and experiences:
            raise InvalidRequest("experiences are of the route's forward view: a reverse run "
                                 "cannot use them")
        # the experiences' read-ahead threads end with the run (`finish`), or with their
        # sources when a start that fails drops them
        exps, exp_ids = (
            load_experiences(self.store, route, ref_id, None if experiences is True else
                             (experiences or []))
            if direction == "forward" and experiences is not False
            else ((), ())
        )
        try:
            navigator = Navigator(run_route, params, experiences=exps)
        except ValueError as error:
            raise InvalidRequest(f"cannot navigate this route: {error}") from error
        try:
            state0 = hw.robot.state()
        except DriverError as error:
            raise HardwareUnavailable(f"robot not available: {error}") from error
        sonars = tuple(hw.robot.sonar_poses)
        if not sonars:
            log.warning("run on a robot without sonar poses: no sonar obstacle stop")
        panorama = recent_panorama()
        found = self.localiser.localise(route_id, ref_id, route, panorama, params)
        lateral = check_lateral(found)
        plan = plan_start(route_id, route, found, direction, sim=sim, lateral=lateral)
        start_m = plan.start_m
        theta0 = math.radians(plan.heading_deg)
        end_m = None if to_m is None else run_end_m(route_id, route, direction, start_m, to_m)
        # the first step's references read and their spectra built here, not in the loop
        # (the navigator is not shared yet)
        navigator.prefetch(
            navigator.initial_state(
                start_m, start_sigma_m=plan.start_sigma_m, theta_delta_rad=theta0
            )
        )
        t0 = hw.clock.now()
        info: dict[str, Any] = {
            "hardware": hw.kind,
            "direction": direction,
            "start_distance_m": start_m,
            "start_sigma_m": plan.start_sigma_m,
            "start_theta_delta_rad": theta0,
            "turn_deg": math.degrees(plan.turn_rad),
            "end_m": end_m,
            "localisation": _localisation_info(found, lateral),
            "started_clock_s": t0,
            "service_params": self.params.to_dict(),
            "experiences": list(exp_ids),
        }
        condition = None
        if hw.sim is not None:
            truth = hw.sim.truth()
            info["start_truth"] = [truth.x_m, truth.y_m, truth.theta_rad]
            condition = hw.sim.condition
        with self._activity.lock:
            self._activity.require_idle("start a run")
            if route_id in self._activity.deleting:
                raise Conflict(f"route {route_id} is being deleted")
            if self.gate.latched:  # pressed while this run was being prepared
                raise Conflict("the E-STOP is latched: release it before starting a run")
            self._on_stop_reason(None)
            run_id = self.store.create_run(
                route_id,
                ref_id,
                method=method,
                params=params.to_dict(),
                condition=condition,
                info=info,
            )
            with self._lock:
                self._requested = None
                self._ending = False
                self._stall = StallMonitor(self.params)
                self._sonars = sonars
            self._activity.run = RunSession(
                store=self.store,
                run_id=run_id,
                route_id=route_id,
                route=run_route,
                navigator=navigator,
                params=self.params,
                started_s=t0,
                start_state=state0,
                start_distance_m=start_m,
                start_sigma_m=plan.start_sigma_m,
                start_theta_delta_rad=theta0,
                submit=self._writer.submit,
                turn_rad=plan.turn_rad,
                direction=direction,
                end_m=end_m,
                experience_ids=exp_ids,
            )
        started = self.get(run_id)
        with self._lock:
            self._started_info = started
        self._on_change()
        return RunStart(
            run_id=run_id,
            references_selected=ref_notice is not None,
            notice=notice,
            start_distance_m=start_m,
            start_heading_deg=plan.heading_deg,
            direction=direction,
            turn_deg=math.degrees(plan.turn_rad),
        )

    def localise(
        self, route_id: int, recent_panorama: Callable[[], NDArray[np.uint8]]
    ) -> Localised:
        """Where the robot is on route `route_id` (the camera image localised along it) and
        whether a run could start there: `hint` says what to do when not (None when it
        could). Uses the route's newest reference set; a route without one is a `Conflict`
        (asking where the robot is changes nothing: a run selects them with the defaults,
        and says so)."""
        record = self._routes.record(route_id)
        if not record.complete:
            raise Conflict(f"route {route_id} is incomplete: teach it again")
        latest = self.store.latest_reference_set(route_id, entries=False)
        if latest is None:
            raise Conflict(
                f"route {route_id} has no references yet: select them, or press Run (which "
                "selects them with the defaults)"
            )
        ref_id, notice = latest.id, None
        route = self._routes.load(ref_id)
        panorama = recent_panorama()
        found = self.localiser.localise(route_id, ref_id, route, panorama, self.nav_params)
        lateral = check_lateral(found)
        hint = None
        detail = None
        try:
            plan_start(
                route_id, route, found, found.direction,
                sim=self.hardware.sim is not None, lateral=lateral,
            )  # fmt: skip
        except NotAtStart as refusal:
            hint, detail = refusal.hint, str(refusal)
        return Localised(
            found, route.length_m, hint=hint, detail=detail, notice=notice, lateral=lateral
        )

    # ------------------------------------------------------------------ stop requests
    def request_stop(self, stop: SafetyStop, run_id: int | None = None) -> bool:
        """Ask the active run (or run `run_id` only) to stop at the next tick; the first
        request wins. Returns whether that run is active."""
        with self._activity.lock:
            run = self._activity.run
            active = run is not None and (run_id is None or run.run_id == run_id)
            with self._lock:
                if active and self._requested is None:
                    self._requested = stop
        return active

    def stop(self, run_id: int) -> RunInfo:
        """Stop a run (the robot stops); a finished run is returned unchanged."""
        with self.gate.lock:
            active = self.request_stop(SafetyStop(StopCode.OPERATOR, ""), run_id)
            if active:
                self.gate.stop()
        if active:
            self.wait_ended(5.0)
        return self.get(run_id)

    def wait_ended(self, timeout_s: float) -> None:
        """Wait (wall clock) until no run is active, at most `timeout_s`, and only while the
        control loop (which ends runs) still runs."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._activity.run is None or not self._loop_running():
                return
            time.sleep(0.01)

    # ------------------------------------------------------------------ the loop's part
    def tick(self, tick: Tick, run: RunSession) -> None:
        """One control tick of `run`: the stop rules, a navigator step on a new frame, the
        command (unless cancelled meanwhile), or the finish."""
        with self._lock:
            requested, stall_monitor, sonars = self._requested, self._stall, self._sonars
        state = tick.state
        stall = None
        if state is not None and stall_monitor is not None:
            stall = stall_monitor.update(tick.t_s, state, run.last_sent.v_mps)
        stop = check_stops(
            requested=requested,
            link_error=tick.link_error,
            camera_error=tick.camera_error,
            frame_age_s=None if tick.frame is None else tick.t_s - tick.frame.stamp_s,
            since_new_frame_s=tick.since_new_frame_s,
            state=state,
            stall=stall,
            sonars=sonars,
            params=self.params,
        )
        if stop is None and state is not None and tick.panorama is None:
            return  # no new frame yet: keep the last command (camera-stale check above)
        if stop is None and state is not None and tick.panorama is not None:
            try:
                decision = run.step(tick.t_s, tick.panorama, state, tick.truth, self._speed_limit())
            except Exception as error:
                log.exception("navigation step failed")
                stop = SafetyStop(StopCode.ERROR, f"{type(error).__name__}: {error}")
            else:
                self._publish_nav(tick.t_s, run)  # before a finish publishes the final state
                if decision.finish is None:
                    self._send_unless_cancelled(run, decision.send.v_mps, decision.send.omega_radps)
                    run.prefetch()  # after the command: the next frames' template spectra
                elif decision.finish == "completed":
                    self.finish(None)
                elif isinstance(decision.finish, SafetyStop):
                    stop = decision.finish
        if stop is not None:
            self.finish(stop)

    def _send_unless_cancelled(self, run: RunSession, v_mps: float, omega_radps: float) -> None:
        with self.gate.lock:
            with self._lock:
                requested = self._requested is not None or self._ending
            cancelled = requested or self._activity.run is not run or self.gate.latched
            if not cancelled:
                self.gate.send(v_mps, omega_radps)

    def finish(self, stop: SafetyStop | None) -> None:
        """Stop the robot and close the active run (completed when `stop` is None)."""
        with self.gate.lock:  # the stop, and no run command after it
            if stop is not None and stop.code is StopCode.ESTOP:
                self.gate.brake()
            else:
                self.gate.stop()
            with self._lock:
                self._ending = True
        # the gate's lock is not held here: an E-STOP never waits for the activity's lock,
        # which may be held across store work
        with self._activity.lock:
            run = self._activity.run
            if run is None:
                return
            self._activity.run = None
            with self._lock:
                self._requested = None
                self._stall = None
                # visible at once through get() while the recording is flushed
                self._finishing[run.run_id] = (
                    "completed" if stop is None else "stopped",
                    None if stop is None else stop.code.value,
                    None if stop is None else stop.reason,
                    run.progress,
                )
            self._on_stop_reason(
                completed_reason(run.direction, run.end_m, run.route.length_m)
                if stop is None else stop.reason
            )  # fmt: skip
        close_experiences(run.navigator.experiences)
        self._writer.flush()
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
        self.telemetry.publish_message(lambda: RunTopic(self.get(run.run_id)))
        self._on_change()

    # ------------------------------------------------------------------ reading runs
    def get(self, run_id: int) -> RunInfo:
        try:
            rec = self.store.run(run_id)
        except RecordNotFound as error:
            raise NotFound(str(error)) from error
        return self._info(rec, self.store.kept_as(rec.id))

    def list(self, route_id: int | None = None) -> list[RunInfo]:
        kept = self.store.kept_runs()
        return [self._info(r, kept.get(r.id)) for r in self.store.runs(route_id)]

    def wait(self, run_id: int, timeout_s: float | None = None) -> RunInfo:
        """Block until the run has ended and its recording is complete in the store (or
        wall-clock `timeout_s`); returns its `RunInfo`."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            info = self.get(run_id)
            with self._lock:
                flushing = run_id in self._finishing
            if info.state != "running" and not flushing:
                return info
            if deadline is not None and time.monotonic() >= deadline:
                return info
            time.sleep(0.05)

    def finishing(self) -> bool:
        """A run has ended and its recording is still being flushed."""
        with self._lock:
            return bool(self._finishing)

    def _info(self, rec: RunRecord, kept_as: int | None = None) -> RunInfo:
        progress = rec.progress
        metrics = rec.metrics
        state, code, reason = rec.state, rec.stop_code, rec.stop_reason
        run = self._activity.run
        if run is not None and run.run_id == rec.id and rec.state == "running":
            progress = run.progress
            metrics = _live_metrics(run)
        with self._lock:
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
            direction=str(rec.info.get("direction", "forward")),
            experiences=tuple(int(i) for i in rec.info.get("experiences", [])),
            kept_as=kept_as,
        )

    # ------------------------------------------------------------------ metrics, telemetry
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
        route = run.route
        reverse = run.direction == "reverse"
        errors = run_errors(
            teach_wheels_m=frames.wheels,
            teach_truth=frames.truth,
            # the forward route's first profile distance (a reverse route's last, mirrored)
            d0_m=float(
                route.length_m - route.profile_distance_m[-1]
                if reverse
                else route.profile_distance_m[0]
            ),
            reverse_length_m=route.length_m if reverse else None,
            run_truth=np.asarray(trace.truth, dtype=np.float64),
            run_distance_m=np.asarray(trace.distance_m, dtype=np.float64),
            completed=completed,
            spacing_m=self.params.waypoint_spacing_m,
            settle_m=self.params.waypoint_settle_m,
        )
        gt = {"completed": completed} if errors is None else errors.to_metrics()
        return {**gt, **base}

    def _publish_nav(self, t: float, run: RunSession) -> None:
        out = run.last_output
        if out is None:
            return
        d = out.diagnostics
        along = float(d.distance_m)
        taught = (
            reverse_distance_m(run.route.length_m, along) if run.direction == "reverse" else along
        )
        self.telemetry.publish_message(
            lambda: NavTopic(
                t_s=t,
                run_id=run.run_id,
                progress=float(out.progress),
                distance_m=along,
                localisation_ok=bool(out.localisation_ok),
                at_end=bool(out.at_end),
                command=out.command,
                sent=run.last_sent,
                diagnostics=d,
                route_id=run.route_id,
                taught_distance_m=taught,
                experiences=run.experience_ids,
            )
        )
        self.telemetry.publish_message(lambda: _references(run, d.ref_a, d.ref_b))
        with self._lock:
            started = self._started_info
        if started is not None and started.id == run.run_id:
            live = replace(
                started,
                progress=run.progress,
                frames=run.seq,
                metrics=_live_metrics(run),
            )
            self.telemetry.publish_message(lambda: RunTopic(live))


def _references(run: RunSession, ref_a: Any, ref_b: Any) -> ReferencesTopic:
    a, b = int(ref_a), int(ref_b)
    refs = run.route.references  # by window: never the whole route
    return ReferencesTopic(refs.front(a, a + 1)[0], refs.front(b, b + 1)[0], a, b)


def _live_metrics(run: RunSession) -> dict[str, Any]:
    """What a running run shows: its rate and frames, and while it turns on the spot first,
    the angle still to turn (deg)."""
    out: dict[str, Any] = {"loop_hz": _round(run.loop_hz()), "frames": run.seq}
    if run.turn is not None:
        out["turning_deg_left"] = round(math.degrees(run.turn.left_rad), 1)
    return out


def _round(value: float, digits: int = 3) -> float | None:
    return None if not math.isfinite(value) else round(value, digits)


def _localisation_info(found: Localisation, lateral: LateralCheck) -> dict[str, Any]:
    """What the start's localisation found, for the run's record (JSON-able)."""
    parallax = lateral.parallax_deg
    return {
        "parallax_deg": parallax if math.isfinite(parallax) else None,
        "distance_m": found.distance_m,
        "direction": found.direction,
        "heading_deg": found.heading_deg,
        "peak": found.peak,
        "margin": found.margin,
        "spread_m": found.spread_m,
        "second_distance_m": (
            found.second_distance_m if math.isfinite(found.second_distance_m) else None
        ),
    }


def completed_reason(direction: Direction, end_m: float | None, length_m: float) -> str:
    """What the console says when a run completes: where it ended (`end_m` on the run's own
    axis, None for the route's end; `length_m` the route's length), on the taught axis."""
    if end_m is not None:
        taught = reverse_distance_m(length_m, end_m) if direction == "reverse" else end_m
        way = ", driving back" if direction == "reverse" else ""
        return f"completed: reached {taught:.1f} m along the route{way}"
    if direction == "reverse":
        return "completed: back at the route's start (driven in reverse)"
    return "completed: reached the end of the route"
