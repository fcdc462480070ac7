"""Autonomous run: one navigator step per camera frame, recorded for replay.

`RunSession.step` turns (frame, robot state) into the command to send, and records the
inputs and decisions of that step (`server.store.RunSample`). The stop rules are two pure
functions: `check_stops` (the sensors and the operator: link, camera, bumpers, sonar, stall,
a requested stop) runs before the navigator, `decide` (route end, localisation lost, the
speed schedule) after it. `decide` is shared with `server.services.replay`, so a replay
re-makes exactly the same decisions from the recorded inputs; the finishes it can make are
`DECIDED_FINISHES`, the only ones a replay can reproduce.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from core.steering import add_curvature, turn_feedforward
from core.turn_in_place import TurnParams, TurnState, start_turn, turn_step
from core.types import STOP, OdometryIncrement, Pose2D, Twist
from server.drivers.base import RobotState, SonarPose
from server.services.models import StopCode
from server.services.params import ServiceParams
from server.services.safety import SafetyStop, check_bumpers, check_sonar, schedule_speed
from server.store import RouteStore, RunSample

if TYPE_CHECKING:
    from core.global_localisation import Direction
    from core.navigator import Navigator, NavState, StepDiagnostics, StepOutput
    from core.route import Route

DIAGNOSTIC_SCALARS: tuple[str, ...] = (
    "ref_a",
    "ref_b",
    "u",
    "theta_a_rad",
    "theta_b_rad",
    "var_a_rad2",
    "var_b_rad2",
    "gate_a",
    "gate_b",
    "observed",
    "theta_delta_rad",
    "theta_var_rad2",
    "sharp_turn",
    "distance_m",
    "concentration",
    "best_score",
    "parallax_a_rad",
    "parallax_b_rad",
    "parallax_rad",
    "steer_theta_rad",
    "steer_bias_radpm",
    "experience_a",
    "experience_b",
)


def compact_diagnostics(diag: StepDiagnostics) -> dict[str, Any]:
    """The scalar diagnostics (with the experience used at A and B) plus the compared
    reference indices and their peak scores, and with experiences the one each compared
    reference used and each experience's best peak (what a run records per step; the ICC
    curves and belief are for the live view only)."""
    out: dict[str, Any] = {}
    for name in DIAGNOSTIC_SCALARS:
        value = getattr(diag, name, None)
        if isinstance(value, (bool, np.bool_)):
            out[name] = bool(value)
        elif isinstance(value, (int, np.integer)):
            out[name] = int(value)
        elif value is not None:
            out[name] = float(value)
    refs = getattr(diag, "ref_indices", None)
    if refs is not None:
        out["ref_indices"] = [int(i) for i in np.asarray(refs).ravel()]
    scores = getattr(diag, "peak_scores", None)
    if scores is not None:
        out["peak_scores"] = [float(s) for s in np.asarray(scores).ravel()]
    best = getattr(diag, "experience_best", None)
    if best is not None and np.asarray(best).size > 1:  # with experiences (issue 18)
        out["ref_experiences"] = [int(e) for e in np.asarray(diag.ref_experiences).ravel()]
        out["experience_best"] = [float(b) for b in np.asarray(best).ravel()]
    return out


def odometry_increment(prev: RobotState, cur: RobotState) -> OdometryIncrement:
    """Wheel travel and heading change between two robot states."""
    return OdometryIncrement(
        left_m=cur.left_m - prev.left_m,
        right_m=cur.right_m - prev.right_m,
        dtheta_rad=cur.theta_rad - prev.theta_rad,
    )


#: The finishes `decide` makes (from the navigator's output); every other stop comes from
#: `check_stops` or from outside the run, which a replay of the recorded steps cannot see.
DECIDED_FINISHES: frozenset[str] = frozenset({"completed", StopCode.LOCALISATION_LOST.value})


def check_stops(
    *,
    requested: SafetyStop | None,
    link_error: str | None,
    camera_error: str | None,
    frame_age_s: float | None,
    since_new_frame_s: float,
    state: RobotState | None,
    stall: SafetyStop | None,
    sonars: tuple[SonarPose, ...],
    params: ServiceParams,
) -> SafetyStop | None:
    """The first reason to stop a run before its navigator step, in priority order.

    `requested` (operator stop, e-stop), the robot link, the camera (an error, or the newest
    frame `frame_age_s` old or no new frame for `since_new_frame_s`, beyond
    `camera_stale_s`), bumpers, a sonar echo in the stopping box (`sonars`: the robot's
    transducer poses), then `stall` (the `StallMonitor`'s verdict for this tick).
    """
    if requested is not None:
        return requested
    if link_error is not None:
        return SafetyStop(StopCode.LINK_LOST, link_error)
    if camera_error is not None:
        return SafetyStop(StopCode.CAMERA_STALE, camera_error)
    if frame_age_s is not None:
        stale = max(frame_age_s, since_new_frame_s)
        if stale > params.camera_stale_s:
            return SafetyStop(StopCode.CAMERA_STALE, f"newest frame is {stale:.2f} s old")
    if state is not None:
        return check_bumpers(state) or check_sonar(state, params, sonars) or stall
    return None


#: A run with its own end (`end_m`) has reached it within this (m): the navigator's own
#: route-end tolerance (`QualityParams.end_tolerance_m`) serves the route's end.
END_REACHED_M = 0.05


@dataclass(frozen=True, slots=True)
class Decision:
    """What the services do with one navigator output.

    `send` goes to the robot; `finish` is None (carry on), ``"completed"`` or a
    `SafetyStop`; `loc_bad_since_s` carries the localisation-lost timer to the next step.
    """

    send: Twist
    finish: str | SafetyStop | None
    loc_bad_since_s: float | None


def decide(
    out: StepOutput,
    *,
    t_s: float,
    started_s: float,
    route_length_m: float,
    speed_limit_mps: float,
    loc_bad_since_s: float | None,
    params: ServiceParams,
    route: Route | None = None,
    end_m: float | None = None,
) -> Decision:
    """Pure decision rules after the navigator: route end (or the run's own end `end_m`, m
    along its route, e.g. a mission leg's), localisation lost, speed schedule."""
    if out.at_end:
        return Decision(STOP, "completed", None)
    if end_m is not None and out.localisation_ok and (
        float(out.diagnostics.distance_m) >= end_m - END_REACHED_M
    ):
        return Decision(STOP, "completed", None)
    if not out.localisation_ok:
        since = t_s if loc_bad_since_s is None else loc_bad_since_s
        if t_s - since >= params.loc_lost_s:
            d = out.diagnostics
            detail = (
                f"at {d.distance_m:.2f} m: best ICC peak {d.best_score:.2f}, "
                f"belief concentration {d.concentration:.2f}"
            )
            return Decision(STOP, SafetyStop(StopCode.LOCALISATION_LOST, detail), since)
        return Decision(STOP, None, since)
    if t_s - started_s >= params.max_run_s:
        return Decision(
            STOP,
            SafetyStop(StopCode.LOCALISATION_LOST, "failed to make progress (run too long)"),
            None,
        )
    distance = float(out.diagnostics.distance_m)
    remaining = (route_length_m if end_m is None else min(end_m, route_length_m)) - distance
    send = schedule_speed(
        out.command,
        elapsed_s=t_s - started_s,
        remaining_m=remaining,
        speed_limit_mps=speed_limit_mps,
        params=params,
    )
    if params.turn_feedforward and route is not None:
        send = turn_feedforward(send, route.turn_rate_at(distance))
    send = add_curvature(send, out.curvature_radpm)  # the steering law's integral action
    return Decision(send, None, None)


@dataclass
class RunTrace:
    """Light per-step series kept in memory for the ground-truth metrics."""

    t_s: list[float] = field(default_factory=list)
    truth: list[tuple[float, float, float]] = field(default_factory=list)
    distance_m: list[float] = field(default_factory=list)


class RunSession:
    """One autonomous run in progress (driven by the runtime's control loop)."""

    def __init__(
        self,
        *,
        store: RouteStore,
        run_id: int,
        route_id: int,
        route: Route,
        navigator: Navigator,
        params: ServiceParams,
        started_s: float,
        start_state: RobotState,
        start_distance_m: float = 0.0,
        start_theta_delta_rad: float = 0.0,
        start_sigma_m: float = 0.0,
        record: bool = True,
        submit: Callable[..., None] | None = None,
        turn_rad: float = 0.0,
        turn_params: TurnParams | None = None,
        direction: Direction = "forward",
        end_m: float | None = None,
        experience_ids: tuple[int, ...] = (),
    ) -> None:
        self.store = store
        #: the stored ids of the navigator's experiences 1..E-1 (issue 18)
        self.experience_ids = experience_ids
        self._submit: Callable[..., None] = submit if submit is not None else _call
        self.run_id = run_id
        self.route_id = route_id
        self.route = route  # for a reverse run the reverse route (`core.reverse`)
        self.direction = direction
        self.end_m = end_m  # where the run ends along its route (m; None: the route's end)
        self.navigator = navigator
        self.params = params
        self.started_s = started_s
        self.start_distance_m = start_distance_m
        self.start_theta_delta_rad = start_theta_delta_rad
        self.start_sigma_m = start_sigma_m  # the initial belief's spread (m)
        self.nav_state: NavState = navigator.initial_state(
            start_distance_m, start_sigma_m=start_sigma_m, theta_delta_rad=start_theta_delta_rad
        )
        self.prev_state = start_state
        #: the turn on the spot before setting off (`core.turn_in_place`), while it lasts
        self.turn: TurnState | None = (
            start_turn(turn_rad, start_state.theta_rad, started_s) if turn_rad else None
        )
        self.turn_params = turn_params if turn_params is not None else TurnParams()
        self.turned_rad = 0.0
        self.seq = 0
        self.progress = 0.0
        self.loc_bad_since_s: float | None = None
        self.last_output: StepOutput | None = None
        self.last_sent: Twist = STOP
        self.trace = RunTrace()
        self.record = record
        self.tick_wall_s: list[float] = []  # wall time of each control tick (runtime)
        self._t_first: float | None = None
        self._t_last = started_s

    def prefetch(self) -> None:
        """Build the template spectra of the next steps (`Navigator.prefetch`)."""
        self.navigator.prefetch(self.nav_state)

    def step(
        self,
        t_s: float,
        panorama: NDArray[np.uint8],
        state: RobotState,
        truth: Pose2D | None,
        speed_limit_mps: float,
    ) -> Decision:
        """Navigate on one frame; record it; return what to send and whether to finish.
        While the run turns on the spot first, the turn's command (nothing recorded)."""
        if self.turn is not None:
            turning = self._turn_step(t_s, state)
            if turning is not None:
                return turning
        if self._t_first is None:
            self._t_first = t_s
        self._t_last = t_s
        odom = odometry_increment(self.prev_state, state)
        self.nav_state, out = self.navigator.step(self.nav_state, panorama, odom)
        decision = decide(
            out,
            t_s=t_s,
            started_s=self.started_s,
            route_length_m=self.route.length_m,
            speed_limit_mps=speed_limit_mps,
            loc_bad_since_s=self.loc_bad_since_s,
            params=self.params,
            route=self.route,
            end_m=self.end_m,
        )
        self.loc_bad_since_s = decision.loc_bad_since_s
        self.prev_state = state
        self.last_output = out
        self.last_sent = decision.send
        self.progress = float(out.progress)
        distance = float(out.diagnostics.distance_m)
        if truth is not None:
            self.trace.t_s.append(t_s)
            self.trace.truth.append((truth.x_m, truth.y_m, truth.theta_rad))
            self.trace.distance_m.append(distance)
        if self.record:
            diag = compact_diagnostics(out.diagnostics)
            diag["speed_limit_mps"] = speed_limit_mps
            self._submit(
                self.store.add_run_sample,
                self.run_id,
                RunSample(
                    seq=self.seq,
                    t_s=t_s,
                    panorama=panorama,
                    odo_left_m=odom.left_m,
                    odo_right_m=odom.right_m,
                    odo_dtheta_rad=odom.dtheta_rad,
                    x_m=state.x_m,
                    y_m=state.y_m,
                    theta_rad=state.theta_rad,
                    cmd_v_mps=out.command.v_mps,
                    cmd_omega_radps=out.command.omega_radps,
                    sent_v_mps=decision.send.v_mps,
                    sent_omega_radps=decision.send.omega_radps,
                    progress=self.progress,
                    distance_m=distance,
                    localisation_ok=bool(out.localisation_ok),
                    at_end=bool(out.at_end),
                    truth=truth,
                    diagnostics=diag,
                ),
            )
        self.seq += 1
        return decision

    def _turn_step(self, t_s: float, state: RobotState) -> Decision | None:
        """One step of the turn on the spot: its command, a stop when it takes too long, or
        None once it is done: the navigator then starts here, its orientation filter at the
        heading found plus the angle turned, and the run's clock (speed ramp, time limit)
        starts now; `on_turned` is told both, for the run's record."""
        assert self.turn is not None
        turn, command, done = turn_step(self.turn, state.theta_rad, self.turn_params)
        if not done:
            if t_s - turn.started_s > self.turn_params.timeout_s:
                left = math.degrees(turn.left_rad)
                reason = f"the turn on the spot was {left:+.0f}\u00b0 short after " + (
                    f"{self.turn_params.timeout_s:.0f} s"
                )
                return Decision(STOP, SafetyStop(StopCode.STALL, reason), None)
            self.turn = turn
            self.last_sent = command
            return Decision(command, None, None)
        self.turn = None
        self.turned_rad = turn.turned_rad
        self.start_theta_delta_rad += turn.turned_rad
        self.nav_state = self.navigator.initial_state(
            self.start_distance_m,
            start_sigma_m=self.start_sigma_m,
            theta_delta_rad=self.start_theta_delta_rad,
        )
        self.prev_state = state
        self.started_s = t_s
        self.on_turned(t_s)
        return None

    def on_turned(self, t_s: float) -> None:
        """Record what the turn on the spot changed (the run's `info`, for a replay)."""
        if self.record:
            self._submit(
                self.store.update_run_info,
                self.run_id,
                {
                    "start_theta_delta_rad": self.start_theta_delta_rad,
                    "turned_deg": math.degrees(self.turned_rad),
                    "started_clock_s": t_s,
                },
            )

    @property
    def turning(self) -> bool:
        """The run is still turning on the spot before it sets off."""
        return self.turn is not None

    def loop_hz(self) -> float:
        """Achieved navigation rate (runtime-clock Hz) over the run so far."""
        if self._t_first is None or self.seq < 2 or self._t_last <= self._t_first:
            return math.nan
        return (self.seq - 1) / (self._t_last - self._t_first)

    @property
    def duration_s(self) -> float:
        return self._t_last - self.started_s


def _call(fn: Callable[..., Any], *args: Any) -> None:
    fn(*args)
