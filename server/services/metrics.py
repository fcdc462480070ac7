"""Ground-truth errors of a simulated run (the paper's Table II): one computation for all.

`run_errors` is what both the live runtime (`RunInfo.metrics`) and `retrace eval`
(`server.eval.closed_loop.measure`) measure a run with. Waypoints lie every `spacing_m` along
the *true* taught path (the teaching run's ground truth, what the paper marked on the ground),
none in turns, none before `settle_m`. When the repeat's true trajectory passes a waypoint,
the lateral error is its perpendicular offset from the taught path and the along-route error
is the navigator's along-route estimate minus the waypoint's distance. Deviation from the
paper: the robot is not stopped at waypoints (see `server.services.ground_truth`).

Two distance axes meet here. The navigator localises on the route's *odometric* axis: the
cumulative travel of the robot centre over the teaching frames, |d(left + right) / 2|
(`core.selection.TeachingLog.distances_m`), shifted so that the route's first reference is 0
(`core.route.Route.profile_distance_m`). The waypoints live on the *true* arclength of the
taught path. `TaughtPath` pairs the two at every teaching frame that moved, and
`ground_truth.odometric_to_path_s` maps the navigator's estimates from one to the other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from server.services.ground_truth import (
    Profile,
    WaypointErrors,
    arclength,
    distinct_mask,
    odometric_to_path_s,
    point_at,
    project,
    waypoint_distances,
    waypoint_errors,
)
from server.services.sample_errors import SampleErrors, sample_errors

FloatArray = NDArray[np.float64]


def route_distances_m(wheels_m: ArrayLike, d0_m: float = 0.0) -> FloatArray:
    """(N,) route distance of each teaching frame: the navigator's along-route axis (m).

    Cumulative |centre travel| from the cumulative wheel distances `wheels_m` (N, 2) (left,
    right), as `core.selection.TeachingLog.distances_m` (0 at the first frame), plus `d0_m`,
    the route distance of the first teaching frame (`core.route.Route.profile_distance_m[0]`:
    minus the first reference's teaching distance, 0 when the first frame is the first
    reference, as `core.selection.select_references` always makes it).
    """
    wheels = np.asarray(wheels_m, dtype=np.float64)
    if wheels.ndim != 2 or wheels.shape[1] != 2:
        raise ValueError(f"wheels_m must be (N, 2) metres, got shape {wheels.shape}")
    centre = 0.5 * (wheels[:, 0] + wheels[:, 1])
    travel: FloatArray = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(centre)))])
    return travel + float(d0_m)


@dataclass(frozen=True, slots=True, eq=False)
class TaughtPath:
    """The true taught path with the route distance of each of its points.

    Attributes
    ----------
    xy : (K, 2) float
        True positions of the teaching frames with ground truth, stationary repeats dropped
        (each point is >= 1 mm from the previous one).
    s_m : (K,) float
        True arclength along `xy` (m, 0 at the first point).
    route_distance_m : (K,) float
        The navigator's route distance of the same frames (`route_distances_m`).
    """

    xy: FloatArray
    s_m: FloatArray
    route_distance_m: FloatArray

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def waypoints(self, spacing_m: float, settle_m: float = 0.0) -> FloatArray:
        """Waypoint arclengths every `spacing_m`, none in turns, none before `settle_m`."""
        wp = waypoint_distances(self.xy, spacing_m)
        return wp[wp >= settle_m]

    def to_path_s(self, route_distance_m: ArrayLike) -> FloatArray:
        """Route distances (the navigator's axis) as true arclength along the taught path."""
        return odometric_to_path_s(self.route_distance_m, self.s_m, route_distance_m)

    def between(self, from_m: float, to_m: float) -> TaughtPath:
        """The part of the path from route distance `from_m` to `to_m` (the navigator's
        axis, m; `from_m` < `to_m`): what a run that starts and ends there (a mission's leg)
        follows. Its arclength starts at 0; its route distances stay on this path's axis."""
        if not from_m < to_m:
            raise ValueError(f"from_m must be < to_m, got {from_m} and {to_m}")
        s0, s1 = (float(v) for v in self.to_path_s([from_m, to_m]))
        inside = (self.s_m > s0) & (self.s_m < s1)
        s = np.concatenate([[s0], self.s_m[inside], [s1]])
        xy = np.column_stack([np.interp(s, self.s_m, self.xy[:, k]) for k in (0, 1)])
        keep = distinct_mask(xy)
        if keep.sum() < 2:
            raise ValueError(f"route distances {from_m}..{to_m} m hold no length of path")
        d = np.interp(s, self.s_m, self.route_distance_m)
        return TaughtPath(xy[keep], arclength(xy[keep]), d[keep])


def taught_path(teach_truth: ArrayLike, route_distance_m: ArrayLike) -> TaughtPath | None:
    """`TaughtPath` of the teaching frames' true poses (N, 3) and route distances (N,).

    Rows whose true position is unknown (NaN) are skipped. None when fewer than two distinct
    true positions remain (nothing to measure against).
    """
    truth = np.asarray(teach_truth, dtype=np.float64)
    dist = np.asarray(route_distance_m, dtype=np.float64).ravel()
    if truth.ndim != 2 or truth.shape[1] < 2 or truth.shape[0] != dist.shape[0]:
        raise ValueError(
            f"teach_truth {truth.shape} and route_distance_m {dist.shape} must be (N, 3), (N,)"
        )
    ok = np.all(np.isfinite(truth[:, :2]), axis=1)
    if ok.sum() < 2:
        return None
    xy, dist = truth[ok, :2], dist[ok]
    keep = distinct_mask(xy)
    if keep.sum() < 2:
        return None
    path = xy[keep]
    return TaughtPath(path, arclength(path), dist[keep])


def reversed_path(taught: TaughtPath, route_length_m: float) -> TaughtPath:
    """`taught` as a reverse run follows it (`core.reverse`): from its end to its start, on
    the reverse route's axis s' = L - s (`route_length_m` = L). Its waypoints are laid from
    the other end, and lateral offsets are positive left of the reverse direction."""
    xy = taught.xy[::-1].copy()
    return TaughtPath(xy, arclength(xy), route_length_m - taught.route_distance_m[::-1])


@dataclass(frozen=True, slots=True, eq=False)
class RunErrors:
    """A run measured against its taught path.

    Attributes
    ----------
    taught : TaughtPath
        What the run was measured against.
    profile : Profile
        The run's true positions (M,) projected on the taught path (arclength, signed
        lateral offset, positive left).
    estimate_s_m : (M,) float
        The navigator's along-route estimate at each step, as taught-path arclength.
    waypoints : WaypointErrors
        Lateral and along-route error at each waypoint (NaN where not reached).
    samples : SampleErrors
        Lateral error over every step and at the turn exits (`sample_errors`).
    end_error_m : float
        Distance from the run's last true position to the taught path's end (m).
    completed : bool
        As given by the caller (the runtime: reached the route end without a safety stop).
    """

    taught: TaughtPath
    profile: Profile
    estimate_s_m: FloatArray
    waypoints: WaypointErrors
    samples: SampleErrors
    end_error_m: float
    completed: bool

    def to_metrics(self) -> dict[str, Any]:
        """The ground-truth part of `RunInfo.metrics` (JSON-ready, cm rounded to 0.01)."""
        return {
            "completed": bool(self.completed),
            "lateral_cm": self.waypoints.lateral_stats_cm().to_json(),
            "along_cm": self.waypoints.along_stats_cm().to_json(),
            "waypoints": int(self.waypoints.s_m.size),
            "waypoints_reached": int(self.waypoints.reached.sum()),
            # every step of the run and the turn exits, not only the waypoints
            **self.samples.to_json(),
            "end_error_cm": round(self.end_error_m * 100, 2),
            "path_length_m": round(self.taught.length_m, 3),
        }


def path_errors(
    taught: TaughtPath,
    run_truth: ArrayLike,
    run_distance_m: ArrayLike,
    *,
    completed: bool,
    spacing_m: float,
    settle_m: float = 0.0,
) -> RunErrors:
    """`RunErrors` of a run against an already built `TaughtPath` (see `run_errors`).

    Parameters
    ----------
    run_truth : (M, 2) or (M, 3) float
        True poses of the run's steps (x_m, y_m[, theta_rad]), M >= 2.
    run_distance_m : (M,) float
        The navigator's along-route estimate at each step (route distance axis).
    """
    truth = np.asarray(run_truth, dtype=np.float64)
    estimate = np.asarray(run_distance_m, dtype=np.float64).ravel()
    if truth.ndim != 2 or truth.shape[1] < 2 or truth.shape[0] < 2:
        raise ValueError(f"run_truth must be (M >= 2, 2 or 3), got shape {truth.shape}")
    if estimate.shape != (truth.shape[0],):
        raise ValueError(f"run_distance_m has shape {estimate.shape}, run_truth {truth.shape}")
    xy = truth[:, :2]
    estimate_s = taught.to_path_s(estimate)
    # the projection follows the run from where it started: its navigator's first estimate
    # (0 for a run from the route's start; part-way along for a localised start)
    first = float(estimate_s[0]) if estimate_s.size and math.isfinite(estimate_s[0]) else 0.0
    profile = project(taught.xy, xy, start_s_m=first)
    errors = waypoint_errors(profile, taught.waypoints(spacing_m, settle_m), estimate_s)
    end = point_at(taught.xy, taught.length_m)
    return RunErrors(
        taught=taught,
        profile=profile,
        estimate_s_m=estimate_s,
        waypoints=errors,
        samples=sample_errors(taught.xy, profile),
        end_error_m=float(math.hypot(*(xy[-1] - end))),
        completed=bool(completed),
    )


def run_errors(
    *,
    teach_wheels_m: ArrayLike,
    teach_truth: ArrayLike,
    d0_m: float,
    run_truth: ArrayLike,
    run_distance_m: ArrayLike,
    completed: bool,
    spacing_m: float,
    settle_m: float = 0.0,
    reverse_length_m: float | None = None,
) -> RunErrors | None:
    """Ground-truth errors of one run, from the stored teaching frames and the run's steps.

    Parameters
    ----------
    teach_wheels_m : (N, 2) float
        Cumulative left / right wheel distance of each teaching frame (m), as stored.
    teach_truth : (N, 3) float
        True teaching poses (x_m, y_m, theta_rad), NaN where unknown.
    d0_m : float
        Route distance of the first teaching frame, `Route.profile_distance_m[0]` (see
        `route_distances_m`; 0 for every route `select_references` made).
    run_truth : (M, 3) float
        True poses of the run's steps.
    run_distance_m : (M,) float
        The navigator's along-route estimate at each step.
    completed : bool
        The run reached the route end without a safety stop (reported as given).
    spacing_m, settle_m : float
        Waypoint spacing along the true taught path; no waypoint before `settle_m`.
    reverse_length_m : float, optional
        For a reverse run: the route's length L (m); the taught path is then read from its
        end (`reversed_path`) and `run_distance_m` is on the reverse route's axis.

    Returns
    -------
    RunErrors, or None when there is no ground truth to measure with (fewer than two
    distinct true teaching positions, or fewer than two run steps).

    Notes
    -----
    The teaching frames' route distances are computed here (`route_distances_m`) on the
    navigator's axis, so the live metrics and the eval cannot disagree on it; the eval
    builds the `TaughtPath` once per route and calls `path_errors` for each run, which is
    the same computation.
    """
    truth = np.asarray(run_truth, dtype=np.float64)
    if truth.ndim != 2 or truth.shape[0] < 2:
        return None
    taught = taught_path(teach_truth, route_distances_m(teach_wheels_m, d0_m))
    if taught is None:
        return None
    if reverse_length_m is not None:
        taught = reversed_path(taught, reverse_length_m)
    return path_errors(
        taught,
        truth,
        run_distance_m,
        completed=completed,
        spacing_m=spacing_m,
        settle_m=settle_m,
    )
