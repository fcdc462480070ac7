"""A recorded run as a trajectory: one row per navigator step, for plots, CSV and exports.

Per step: the runtime-clock time, the navigator's along-route distance (m), its estimate
(distance, θδ, and the pose that implies on the taught path), the robot's odometry pose,
the command (the navigator's and the one sent), the best ICC peak and, on the simulator,
the true pose and the lateral error from the taught path.

The lateral error is the one computation of the project (`server.services.metrics`
`run_errors`: true run position projected on the true taught path, positive left), so the
page's plot, the run's metrics and the eval agree.

Frames: on the simulator (every teaching frame has ground truth) the taught path, the
estimate and the truth are in the simulator's ``world`` frame; otherwise in the ``route``
frame, the teaching odometry. The odometry pose is always the run's own odometry frame.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from server.services.errors import InvalidRequest, NotFound
from server.services.metrics import route_distances_m, run_errors
from server.services.params import ServiceParams
from server.services.references import load_route
from server.store import RecordNotFound, RouteStore, RunRecord, RunSample

FloatArray = NDArray[np.float64]
Frame = Literal["world", "route"]

#: CSV columns, in order (units in the names; empty cells where a value does not exist).
CSV_COLUMNS: tuple[str, ...] = (
    "seq",
    "t_s",
    "distance_m",
    "progress",
    "estimate_x_m",
    "estimate_y_m",
    "estimate_theta_rad",
    "theta_delta_rad",
    "odom_x_m",
    "odom_y_m",
    "odom_theta_rad",
    "cmd_v_mps",
    "cmd_omega_radps",
    "sent_v_mps",
    "sent_omega_radps",
    "peak",
    "localisation_ok",
    "truth_x_m",
    "truth_y_m",
    "truth_theta_rad",
    "lateral_cm",
)


@dataclass(frozen=True, slots=True, eq=False)
class RunTrajectory:
    """A run's steps as arrays (M steps) with the taught path they are drawn over.

    Attributes
    ----------
    run : the run record (state, stop code and reason).
    frame : ``"world"`` (simulator ground truth) or ``"route"`` (teaching odometry).
    taught_xy : (N, 2) the taught path in `frame` (m).
    seq, t_s, distance_m, progress : (M,) step number, runtime-clock time (s), the
        navigator's route distance (m) and progress (0..1).
    estimate : (M, 3) the pose the estimate implies in `frame`: the taught pose at
        `distance_m`, heading + θδ (x_m, y_m, theta_rad).
    theta_delta_rad : (M,) the Kalman filter's θδ (rad, NaN where not recorded).
    odometry : (M, 3) the robot's odometry pose (x_m, y_m, theta_rad).
    command : (M, 4) cmd_v_mps, cmd_omega_radps, sent_v_mps, sent_omega_radps.
    peak : (M,) the best ICC peak score of the step (NaN where not recorded).
    localisation_ok : (M,) bool.
    truth : (M, 3) true pose (NaN off the simulator).
    lateral_m : (M,) signed lateral error from the true taught path, positive left (m; NaN
        where there is no ground truth).
    """

    run: RunRecord
    frame: Frame
    taught_xy: FloatArray
    seq: NDArray[np.int64]
    t_s: FloatArray
    distance_m: FloatArray
    progress: FloatArray
    estimate: FloatArray
    theta_delta_rad: FloatArray
    odometry: FloatArray
    command: FloatArray
    peak: FloatArray
    localisation_ok: NDArray[np.bool_]
    truth: FloatArray
    lateral_m: FloatArray

    def __len__(self) -> int:
        return int(self.seq.shape[0])

    def stops(self) -> list[dict[str, Any]]:
        """Where the run ended and why (one entry for a finished run, none while running)."""
        if self.run.state == "running" or len(self) == 0:
            return []
        return [
            {
                "t_s": float(self.t_s[-1]),
                "distance_m": float(self.distance_m[-1]),
                "state": self.run.state,
                "code": self.run.stop_code or self.run.state,
                "reason": self.run.stop_reason or self.run.state,
            }
        ]

    def rows(self) -> list[dict[str, Any]]:
        """One flat dict per step with the `CSV_COLUMNS` (None where a value is missing)."""
        out: list[dict[str, Any]] = []
        for k in range(len(self)):
            values = (
                int(self.seq[k]),
                self.t_s[k],
                self.distance_m[k],
                self.progress[k],
                *self.estimate[k],
                self.theta_delta_rad[k],
                *self.odometry[k],
                *self.command[k],
                self.peak[k],
                bool(self.localisation_ok[k]),
                *self.truth[k],
                self.lateral_m[k] * 100.0,
            )
            out.append(dict(zip(CSV_COLUMNS, map(_plain, values), strict=True)))
        return out

    def to_csv(self) -> str:
        """The rows as CSV text (header line first)."""
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
        writer.writeheader()
        for row in self.rows():
            writer.writerow({k: "" if v is None else v for k, v in row.items()})
        return buf.getvalue()


def _plain(value: Any) -> Any:
    """JSON-ready: numpy scalars to Python, NaN to None."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    v = float(value)
    return None if not math.isfinite(v) else v


def _diag(samples: list[RunSample], name: str) -> FloatArray:
    return np.array([float(s.diagnostics.get(name, math.nan)) for s in samples], dtype=np.float64)


def pose_at(route_distance_m: FloatArray, poses: FloatArray, distance_m: FloatArray) -> FloatArray:
    """(M, 3) poses interpolated at `distance_m` along a path whose frames lie at the
    non-decreasing `route_distance_m` (N,); headings are unwrapped before interpolating."""
    theta = np.unwrap(poses[:, 2])
    return np.stack(
        [np.interp(distance_m, route_distance_m, poses[:, i]) for i in (0, 1)]
        + [np.interp(distance_m, route_distance_m, theta)],
        axis=1,
    )


def run_trajectory(store: RouteStore, run_id: int) -> RunTrajectory:
    """The trajectory of recorded run `run_id` (see the module docstring).

    Raises `NotFound` for an unknown run and `InvalidRequest` for one whose recorded steps
    were dropped.
    """
    try:
        rec = store.run(run_id)
        samples = store.run_samples(run_id, images=False)
        teach = store.teach_frames(rec.route_id, images=False)
    except RecordNotFound as error:
        raise NotFound(str(error)) from error
    if rec.info.get("samples_dropped"):
        raise InvalidRequest(f"run {run_id}'s recorded steps were dropped: no trajectory")
    d0 = float(load_route(store, rec.reference_set_id).profile_distance_m[0])
    teach_d = route_distances_m(teach.wheels, d0)
    world = len(teach) >= 2 and bool(np.all(np.isfinite(teach.truth)))
    taught_poses = teach.truth if world else teach.poses
    m = len(samples)
    distance = np.array([s.distance_m for s in samples], dtype=np.float64)
    theta_delta = _diag(samples, "theta_delta_rad")
    estimate = np.zeros((m, 3))
    if m and len(teach) >= 1:
        estimate = pose_at(teach_d, taught_poses, distance)
        estimate[:, 2] += np.nan_to_num(theta_delta)
    truth = np.array(
        [
            (math.nan,) * 3 if s.truth is None else (s.truth.x_m, s.truth.y_m, s.truth.theta_rad)
            for s in samples
        ],
        dtype=np.float64,
    ).reshape(m, 3)
    lateral = np.full(m, math.nan)
    if m >= 2 and np.all(np.isfinite(truth)):
        sparams = ServiceParams.from_dict(rec.info.get("service_params", {}))
        errors = run_errors(
            teach_wheels_m=teach.wheels,
            teach_truth=teach.truth,
            d0_m=d0,
            run_truth=truth,
            run_distance_m=distance,
            completed=rec.state == "completed",
            spacing_m=sparams.waypoint_spacing_m,
            settle_m=sparams.waypoint_settle_m,
        )
        if errors is not None:
            lateral = np.asarray(errors.profile.lateral_m, dtype=np.float64)
    return RunTrajectory(
        run=rec,
        frame="world" if world else "route",
        taught_xy=np.asarray(taught_poses[:, :2], dtype=np.float64),
        seq=np.array([s.seq for s in samples], dtype=np.int64),
        t_s=np.array([s.t_s for s in samples], dtype=np.float64),
        distance_m=distance,
        progress=np.array([s.progress for s in samples], dtype=np.float64),
        estimate=estimate,
        theta_delta_rad=theta_delta,
        odometry=np.array([(s.x_m, s.y_m, s.theta_rad) for s in samples]).reshape(m, 3),
        command=np.array(
            [(s.cmd_v_mps, s.cmd_omega_radps, s.sent_v_mps, s.sent_omega_radps) for s in samples]
        ).reshape(m, 4),
        peak=_diag(samples, "best_score"),
        localisation_ok=np.array([s.localisation_ok for s in samples], dtype=bool),
        truth=truth,
        lateral_m=lateral,
    )
