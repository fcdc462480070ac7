"""Ground-truth metrics of a simulated run (the paper's Table II), via `server.eval.metrics`.

Waypoints lie every `waypoint_spacing_m` along the *true* taught path (the teaching run's
ground truth, what the paper marked on the ground), none in turns, none before
`waypoint_settle_m`. When the repeat's true trajectory passes a waypoint, the lateral error
is its perpendicular offset from the taught path and the along-route error is the
navigator's along-route estimate minus the waypoint's distance. Deviation from the paper:
the robot is not stopped at waypoints (see `server.eval.metrics`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server.eval import metrics as gt


def run_metrics(
    *,
    teach_truth: NDArray[np.float64],
    teach_distance_m: NDArray[np.float64],
    run_truth: NDArray[np.float64],
    run_distance_m: NDArray[np.float64],
    completed: bool,
    spacing_m: float,
    settle_m: float = 0.0,
) -> dict[str, Any]:
    """Metrics dict for `RunInfo.metrics`.

    Parameters
    ----------
    teach_truth : (N, 3) true teaching poses (x_m, y_m, theta_rad), NaN where unknown.
    teach_distance_m : (N,) the route's odometric along-route distance of each teaching frame.
    run_truth : (M, 3) true poses of the run's steps.
    run_distance_m : (M,) navigator's along-route estimate at each step.
    completed : the run reached the route end without a safety stop.
    """
    out: dict[str, Any] = {"completed": bool(completed)}
    ok = np.all(np.isfinite(teach_truth[:, :2]), axis=1)
    if ok.sum() < 2 or run_truth.shape[0] < 2:
        return out
    path_all = teach_truth[ok, :2]
    path = gt.dedupe(path_all)
    teach_path_s = gt.arclength(path_all)
    est_s = gt.odometric_to_path_s(teach_distance_m[ok], teach_path_s, run_distance_m)
    waypoints = gt.waypoint_distances(path, spacing_m)
    waypoints = waypoints[waypoints >= settle_m]
    profile = gt.project(path, run_truth[:, :2])
    errors = gt.waypoint_errors(profile, waypoints, est_s)
    end_xy = path[-1]
    final = run_truth[-1, :2]
    out.update(
        lateral_cm=errors.lateral_stats_cm().to_json(),
        along_cm=errors.along_stats_cm().to_json(),
        waypoints=int(waypoints.size),
        waypoints_reached=int(errors.reached.sum()),
        max_lateral_anywhere_cm=round(float(np.max(np.abs(profile.lateral_m))) * 100, 2),
        lateral_route_cm={  # every step of the run, not only the waypoints (turns included)
            "max": round(float(np.max(np.abs(profile.lateral_m))) * 100, 2),
            "avg": round(float(np.mean(np.abs(profile.lateral_m))) * 100, 2),
        },
        end_error_cm=round(float(math.hypot(*(final - end_xy))) * 100, 2),
        path_length_m=round(float(gt.arclength(path)[-1]), 3),
    )
    return out
