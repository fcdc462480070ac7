"""`run_errors`: one ground-truth measurement for the live runtime and for `retrace eval`.

Known answers on a straight taught path; the runtime-style call (stored teaching frames in)
and the eval-style call (`closed_loop.measure` on a `TaughtRoute`) must agree.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core.params import SelectionParams
from core.selection import TeachingLog, select_references
from core.types import Pose2D
from server.eval.closed_loop import TaughtRoute, measure
from server.eval.experiments import Condition, Experiment
from server.services.metrics import (
    route_distances_m,
    run_errors,
    taught_path,
)
from server.store import RunSample

ODO_SCALE = 1.02  # the teaching odometry over-counts travel by 2 %
LATERAL_M = 0.1  # the run is 10 cm left of the taught path


def straight_teaching(length_m: float = 30.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stored teaching frames of a straight drive along +x: true poses (N, 3), odometry
    poses (N, 3), wheel distances (N, 2). The robot stands still for 5 frames first."""
    x = np.concatenate([np.zeros(5), np.arange(0.0, length_m + 1e-9, 0.05)])
    truth = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    odo = ODO_SCALE * x
    poses = np.stack([odo, np.zeros_like(x), np.zeros_like(x)], axis=1)
    wheels = np.stack([odo, odo], axis=1)
    return truth, poses, wheels


def offset_run(end_m: float = 30.0, d0_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A run LATERAL_M to the left, its navigator localised exactly on the route axis."""
    x = np.arange(0.0, end_m, 0.04)
    truth = np.stack([x, np.full_like(x, LATERAL_M), np.zeros_like(x)], axis=1)
    return truth, ODO_SCALE * x + d0_m


def taught_route(teach_truth: np.ndarray, wheels: np.ndarray, d0_m: float) -> TaughtRoute:
    """What `closed_loop.teach_route` keeps of a taught route."""
    path = taught_path(teach_truth, route_distances_m(wheels, d0_m))
    assert path is not None
    return TaughtRoute(
        route="short",
        db_dir=Path("/nonexistent"),
        route_id=1,
        path_xy=path.xy,
        path_s_m=path.s_m,
        odometric_s_m=path.route_distance_m,
        length_m=float(path.route_distance_m[-1]),
        frames=len(teach_truth),
        references=90,
        reference_bytes=1000,
        wall_s=1.0,
        sim_s=1.0,
    )


def as_samples(truth: np.ndarray, distance_m: np.ndarray) -> list[RunSample]:
    empty = np.zeros((0, 0), np.uint8)
    return [
        RunSample(
            i, 0.1 * i, empty, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0.5, float(d), True, False,
            truth=Pose2D(float(x), float(y), float(th)),
        )
        for i, ((x, y, th), d) in enumerate(zip(truth, distance_m, strict=True))
    ]  # fmt: skip


@pytest.mark.parametrize("d0_m", [0.0, -1.5])
def test_runtime_and_eval_calls_agree_on_an_offset_straight_run(d0_m: float) -> None:
    teach_truth, _, wheels = straight_teaching()
    run_truth, run_distance = offset_run(d0_m=d0_m)
    live = run_errors(
        teach_wheels_m=wheels,
        teach_truth=teach_truth,
        d0_m=d0_m,
        run_truth=run_truth,
        run_distance_m=run_distance,
        completed=True,
        spacing_m=5.0,
        settle_m=0.0,
    )
    assert live is not None
    result = measure(
        taught_route(teach_truth, wheels, d0_m),
        Experiment("quick", "quick/01", "short", Condition("9:14", "sunny"), "zk",
                   waypoint_spacing_m=5.0),
        as_samples(run_truth, run_distance),
        state="completed",
        stop_reason=None,
        service_metrics={},
        wall_s=1.0,
        sim_s=1.0,
    )  # fmt: skip
    # the known answer: 10 cm left at every waypoint, no along-route error
    assert live.waypoints.s_m.tolist() == [5.0, 10.0, 15.0, 20.0, 25.0]
    np.testing.assert_allclose(live.waypoints.lateral_m, LATERAL_M, atol=1e-9)
    np.testing.assert_allclose(live.waypoints.along_m, 0.0, atol=1e-9)
    # both calls measure the same thing
    np.testing.assert_array_equal(result.waypoints.s_m, live.waypoints.s_m)
    np.testing.assert_array_equal(result.waypoints.lateral_m, live.waypoints.lateral_m)
    np.testing.assert_array_equal(result.waypoints.along_m, live.waypoints.along_m)
    assert result.end_error_m == live.end_error_m
    assert result.trace is not None
    np.testing.assert_array_equal(result.trace.estimate_s_m, live.estimate_s_m)
    metrics = live.to_metrics()
    assert metrics["lateral_cm"] == {"max": 10.0, "avg": 10.0, "std": 0.0}
    assert metrics["along_cm"] == {"max": 0.0, "avg": 0.0, "std": 0.0}
    assert metrics["waypoints"] == metrics["waypoints_reached"] == 5
    assert result.lateral_cm.avg == pytest.approx(metrics["lateral_cm"]["avg"])
    assert metrics["path_length_m"] == pytest.approx(30.0)


def test_the_route_axis_offset_is_the_along_route_error_if_ignored() -> None:
    """Estimates on an axis starting 1.5 m into the teaching log, measured as if it started
    at the first frame: every waypoint is 1.5 m (odometric) behind."""
    teach_truth, _, wheels = straight_teaching()
    run_truth, run_distance = offset_run(d0_m=-1.5)
    errors = run_errors(
        teach_wheels_m=wheels, teach_truth=teach_truth, d0_m=0.0, run_truth=run_truth,
        run_distance_m=run_distance, completed=True, spacing_m=5.0,
    )  # fmt: skip
    assert errors is not None
    np.testing.assert_allclose(errors.waypoints.along_m, -1.5 / ODO_SCALE, atol=1e-9)


def test_no_ground_truth_gives_none() -> None:
    teach_truth, _, wheels = straight_teaching()
    run_truth, run_distance = offset_run()
    unknown = np.full_like(teach_truth, np.nan)
    common = {"completed": True, "spacing_m": 5.0, "d0_m": 0.0}
    assert run_errors(teach_wheels_m=wheels, teach_truth=unknown, run_truth=run_truth,
                      run_distance_m=run_distance, **common) is None  # fmt: skip
    assert run_errors(teach_wheels_m=wheels, teach_truth=teach_truth, run_truth=run_truth[:1],
                      run_distance_m=run_distance[:1], **common) is None  # fmt: skip


def test_route_distances_are_the_navigators_axis() -> None:
    """Same numbers as `TeachingLog.distances_m` shifted to the first reference, as
    `core.route.Route.build` does, on a teacher who reverses."""
    rng = np.random.default_rng(3)
    steps = rng.normal(0.03, 0.05, size=(200, 2))  # some negative: reversing
    wheels = np.concatenate([[[0.0, 0.0]], np.cumsum(steps, axis=0)])
    theta = np.cumsum(rng.normal(0.0, 0.02, size=len(wheels)))
    poses = np.stack([np.zeros_like(theta), np.zeros_like(theta), theta], axis=1)
    log = TeachingLog(
        panoramas=np.zeros((len(wheels), 1, 1), np.uint8),
        poses=poses,
        wheels=wheels,
        stamps=np.arange(len(wheels), dtype=np.float64),
    )
    np.testing.assert_array_equal(route_distances_m(wheels), log.distances_m())
    first = float(select_references(log, SelectionParams()).distances_m[0])
    np.testing.assert_array_equal(route_distances_m(wheels, -first), log.distances_m() - first)
