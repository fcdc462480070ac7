"""Scripted teleop for tests and `retrace eval`: an "operator" who drives a polyline.

The operator may look at the simulator's ground truth (a human teacher sees where the robot
is); the robot itself only ever gets teleop commands through the `Runtime`'s public teleop
API, exactly as from the browser, so the dead-man watchdog and the teaching recorder are
exercised as in real use. Steering is pure pursuit on the true pose.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.types import Pose2D

if TYPE_CHECKING:
    from server.services.models import TeachSummary
    from server.services.runtime import Runtime


@dataclass(frozen=True, slots=True)
class PursuitParams:
    """Pure-pursuit operator.

    Attributes
    ----------
    speed_mps, turn_speed_mps:
        Forward speed on straights and where the path ahead turns by more than
        `turn_deg` within `turn_lookahead_m`.
    lookahead_m:
        Pure-pursuit look-ahead distance (m): 1.2 m rounds a 90 degree corner with a ~1 m
        radius, a turn the repeat (0.45 m/s, |omega| <= 0.8 rad/s) can follow.
    rate_hz:
        Command rate (runtime-clock Hz; the browser sends ~20 Hz).
    max_omega_radps:
        Turn-rate clamp.
    goal_tolerance_m:
        Stop once within this of the polyline's end (m).
    """

    speed_mps: float = 0.5
    turn_speed_mps: float = 0.3
    lookahead_m: float = 1.2
    turn_deg: float = 30.0
    turn_lookahead_m: float = 2.0
    rate_hz: float = 20.0
    max_omega_radps: float = 0.5
    goal_tolerance_m: float = 0.05


@dataclass(frozen=True, slots=True)
class DriveResult:
    """How the scripted drive went: commands sent, time taken (runtime clock), end error."""

    commands: int
    duration_s: float
    end_error_m: float


class Polyline:
    """A path of (N, 2) world points with arclength helpers."""

    def __init__(self, points: ArrayLike) -> None:
        xy = np.asarray(points, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 2:
            raise ValueError(f"points must be (N >= 2, 2), got {xy.shape}")
        keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-9])
        self.xy: NDArray[np.float64] = xy[keep]
        seg = np.diff(self.xy, axis=0)
        self.seg = seg
        self.seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self.s = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.length_m = float(self.s[-1])

    def point(self, s_m: float) -> NDArray[np.float64]:
        s = min(max(s_m, 0.0), self.length_m)
        return np.array([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])])

    def heading(self, s_m: float) -> float:
        i = int(np.clip(np.searchsorted(self.s, s_m, side="right") - 1, 0, len(self.seg) - 1))
        return math.atan2(self.seg[i, 1], self.seg[i, 0])

    def project(self, x: float, y: float, s_hint: float, window_m: float = 3.0) -> float:
        """Arclength of the nearest point, searching near `s_hint` (monotone progress)."""
        lo = max(int(np.searchsorted(self.s, s_hint - window_m)) - 1, 0)
        hi = min(int(np.searchsorted(self.s, s_hint + window_m)) + 1, len(self.seg))
        a = self.xy[lo:hi]
        d = self.seg[lo:hi]
        q = np.array([x, y]) - a
        t = np.clip(
            np.einsum("ij,ij->i", q, d) / np.maximum(self.seg_len[lo:hi] ** 2, 1e-18), 0.0, 1.0
        )
        foot = a + t[:, None] * d
        k = int(np.argmin(np.hypot(*(np.array([x, y]) - foot).T)))
        return float(self.s[lo + k] + t[k] * self.seg_len[lo + k])


def pursuit_command(
    path: Polyline, pose: Pose2D, s_m: float, params: PursuitParams
) -> tuple[float, float]:
    """(v, omega) steering `pose` (at arclength `s_m`) along `path`."""
    target = path.point(s_m + params.lookahead_m)
    dx, dy = target[0] - pose.x_m, target[1] - pose.y_m
    alpha = math.atan2(dy, dx) - pose.theta_rad
    alpha = math.atan2(math.sin(alpha), math.cos(alpha))
    dist = max(math.hypot(dx, dy), 1e-6)
    turn_ahead = abs(_wrap(path.heading(s_m + params.turn_lookahead_m) - path.heading(s_m)))
    v = params.turn_speed_mps if math.degrees(turn_ahead) > params.turn_deg else params.speed_mps
    if abs(alpha) > math.radians(60):  # badly misaligned: turn first, creep
        v = 0.1
    remaining = path.length_m - s_m
    v = min(v, max(0.08, remaining))  # slow down to the goal
    omega = 2.0 * v * math.sin(alpha) / dist
    omega = max(-params.max_omega_radps, min(params.max_omega_radps, omega))
    return v, omega


def drive_polyline(
    runtime: Runtime,
    points: ArrayLike,
    *,
    params: PursuitParams | None = None,
    client_id: str = "scripted-operator",
    timeout_s: float | None = None,
    wait: Callable[[float], None] | None = None,
) -> DriveResult:
    """Drive the simulated robot along `points` by teleop; stops at the end.

    `timeout_s` is runtime-clock seconds (default: 3x the path length at the slow speed).
    `wait(seconds)` passes the time between commands: the clock's `sleep` by default (the
    operator acts whenever its thread wakes), or a `server.sim.stepping.Stepper.sleep`
    for commands that land on the same simulated steps on every invocation.
    """
    p = params or PursuitParams()
    path = Polyline(points)
    clock = runtime.hardware.clock
    pause = wait if wait is not None else clock.sleep
    limit = timeout_s if timeout_s is not None else 3.0 * path.length_m / p.turn_speed_mps + 10
    t0 = clock.now()
    s = 0.0
    commands = 0
    pose = runtime.sim_truth()
    s = path.project(pose.x_m, pose.y_m, 0.0)
    period = 1.0 / p.rate_hz
    try:
        while clock.now() - t0 < limit:
            pose = runtime.sim_truth()
            s = path.project(pose.x_m, pose.y_m, s)
            end = path.xy[-1]
            if s >= path.length_m - p.goal_tolerance_m or (
                math.hypot(end[0] - pose.x_m, end[1] - pose.y_m) < p.goal_tolerance_m
            ):
                break
            v, w = pursuit_command(path, pose, s, p)
            runtime.teleop_command(client_id, v, w)
            commands += 1
            pause(period)
    finally:
        runtime.teleop_release(client_id)
    # let the robot come to rest (deceleration) before the caller stops teaching
    pause(0.8)
    pose = runtime.sim_truth()
    end = path.xy[-1]
    return DriveResult(commands, clock.now() - t0, math.hypot(end[0] - pose.x_m, end[1] - pose.y_m))


def drive_route(
    runtime: Runtime,
    route: Any,
    *,
    params: PursuitParams | None = None,
    client_id: str = "scripted-operator",
    wait: Callable[[float], None] | None = None,
) -> DriveResult:
    """`drive_polyline` along a world route (`server.sim.world.RoutePath`, `.waypoints`)."""
    return drive_polyline(runtime, route.waypoints, params=params, client_id=client_id, wait=wait)


def teach_route(
    runtime: Runtime,
    name: str,
    points: ArrayLike,
    *,
    params: PursuitParams | None = None,
) -> tuple[TeachSummary, DriveResult]:
    """Teach a route: `teach_start`, drive `points` by scripted teleop, `teach_stop`."""
    runtime.teach_start(name)
    try:
        result = drive_polyline(runtime, points, params=params)
    except BaseException:
        runtime.teach_stop()
        raise
    return runtime.teach_stop(), result


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))
