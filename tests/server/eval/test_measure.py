"""`closed_loop.measure`: ground-truth errors of a recorded run (synthetic samples)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core.types import Pose2D
from server.eval.closed_loop import TaughtRoute, measure
from server.eval.experiments import Condition, Experiment
from server.services.ground_truth import arclength
from server.store import RunSample


def taught_straight(length: float = 30.0, odo_scale: float = 1.02) -> TaughtRoute:
    x = np.arange(0.0, length + 1e-9, 0.06)
    path = np.stack([x, np.zeros_like(x)], axis=1)
    s = arclength(path)
    return TaughtRoute(
        "short",
        Path("/nonexistent"),
        1,
        path,
        s,
        s * odo_scale,
        float(s[-1] * odo_scale),
        len(x),
        90,
        1000,
        1.0,
        1.0,
    )


def samples(xs: np.ndarray, y: float, distance: np.ndarray) -> list[RunSample]:
    empty = np.zeros((0, 0), np.uint8)
    return [
        RunSample(
            i,
            0.1 * i,
            empty,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0.5,
            float(d),
            True,
            False,
            truth=Pose2D(float(x), y, 0.0),
        )
        for i, (x, d) in enumerate(zip(xs, distance, strict=True))
    ]


def experiment(method: str = "zk") -> Experiment:
    return Experiment(
        "quick",
        "quick/01",
        "short",
        Condition("9:14", "sunny"),
        method,  # type: ignore[arg-type]
        waypoint_spacing_m=5.0,
    )


def test_offset_run_gives_the_offset_at_every_waypoint_and_completes() -> None:
    taught = taught_straight()
    xs = np.arange(0.0, 30.0, 0.06)
    # the navigator's odometric estimate: true distance * 1.02 + 7 cm
    run = samples(xs, -0.04, xs * 1.02 + 0.07 * 1.02)
    r = measure(
        taught,
        experiment(),
        run,
        state="completed",
        stop_reason=None,
        service_metrics={},
        wall_s=1.0,
        sim_s=50.0,
    )
    assert r.completed
    assert r.waypoints.s_m.tolist() == [5.0, 10.0, 15.0, 20.0, 25.0]
    np.testing.assert_allclose(r.waypoints.lateral_m, -0.04, atol=1e-9)
    np.testing.assert_allclose(r.waypoints.along_m, 0.07, atol=1e-6)
    assert r.lateral_cm.avg == pytest.approx(4.0)
    assert r.progress == pytest.approx(1.0, abs=0.01)
    assert r.trace is not None and r.trace.truth_xy.shape == (len(xs), 2)


def test_a_run_that_stops_early_is_not_completed_even_if_the_service_says_so() -> None:
    taught = taught_straight()
    xs = np.arange(0.0, 12.0, 0.06)
    r = measure(
        taught,
        experiment(),
        samples(xs, 0.0, xs),
        state="completed",
        stop_reason=None,
        service_metrics={},
        wall_s=1.0,
        sim_s=20.0,
    )
    assert not r.completed
    assert r.end_error_m == pytest.approx(18.06, abs=0.1)
    assert int(r.waypoints.reached.sum()) == 2
    assert r.progress == pytest.approx(0.4, abs=0.01)


def test_a_reverse_run_is_measured_from_the_routes_end_on_the_reverse_axis() -> None:
    """A reverse run from x = 30 to x = 0, 4 cm to its left (y = -0.04: the taught path's
    right), its estimate on the reverse axis L - s (+ 7 cm): offset and along-route error
    at every waypoint, laid from the route's end, and it ends at the taught start."""
    taught = taught_straight()
    length = taught.length_m
    xs = np.arange(30.0, -1e-9, -0.06)
    run = samples(xs, -0.04, length - xs * 1.02 + 0.07 * 1.02)
    reverse = Experiment(
        "network", "network/reverse-1", "short", Condition("9:14", "sunny"), "zk",
        waypoint_spacing_m=5.0, direction="reverse",
    )
    r = measure(
        taught, reverse, run, state="completed", stop_reason=None, service_metrics={},
        wall_s=1.0, sim_s=50.0, route_length_m=length,
    )
    assert r.completed and r.end_error_m < 0.07
    assert r.waypoints.s_m.size == 5 and int(r.waypoints.reached.sum()) == 5
    np.testing.assert_allclose(r.waypoints.lateral_m, 0.04, atol=1e-9)  # left of the way
    np.testing.assert_allclose(r.waypoints.along_m, 0.07, atol=1e-6)
    assert r.progress == pytest.approx(1.0, abs=0.01)
    with pytest.raises(ValueError, match="route's length"):
        measure(
            taught, reverse, run, state="completed", stop_reason=None, service_metrics={},
            wall_s=1.0, sim_s=50.0,
        )


def test_no_truth_is_a_failed_result() -> None:
    r = measure(
        taught_straight(),
        experiment(),
        [],
        state="stopped",
        stop_reason="camera stale",
        service_metrics={},
        wall_s=1.0,
        sim_s=0.0,
    )
    assert not r.completed and r.stop_reason == "camera stale"
    assert r.lateral_cm.n == 0


def test_closed_loop_figures_from_measured_runs(tmp_path: Path) -> None:
    from server.eval.trajectory_plots import closed_loop_figures, worst

    taught = taught_straight()
    xs = np.arange(0.0, 30.0, 0.06)
    good = measure(
        taught,
        experiment("zk"),
        samples(xs, 0.01, xs * 1.02),
        state="completed",
        stop_reason=None,
        service_metrics={},
        wall_s=1.0,
        sim_s=50.0,
    )
    bad = measure(
        taught,
        experiment("matsumoto"),
        samples(xs, -0.2, xs * 1.02),
        state="completed",
        stop_reason=None,
        service_metrics={},
        wall_s=1.0,
        sim_s=50.0,
    )
    assert worst([good, bad], "matsumoto") is bad
    figures = closed_loop_figures([good, bad], {"short": taught}, tmp_path)
    names = {f.filename for f in figures}
    assert names == {"trajectories-quick.png", "error-quick.png"}
    assert all((tmp_path / n).stat().st_size > 10_000 for n in names)


def test_a_run_from_part_way_along_is_measured_from_where_it_started() -> None:
    """A localised start 18 m along a 30 m route, 3 cm to the right: the error over every
    step and at the waypoints ahead is the 3 cm, not the distance to the route's start."""
    taught = taught_straight()
    xs = np.arange(18.0, 30.0, 0.06)
    r = measure(
        taught, experiment(), samples(xs, -0.03, xs * 1.02), state="completed",
        stop_reason=None, service_metrics={}, wall_s=1.0, sim_s=20.0,
    )
    assert r.completed
    assert r.samples is not None and r.samples.max_cm == pytest.approx(3.0, abs=1e-6)
    reached = r.waypoints.reached
    assert r.waypoints.s_m[reached].tolist() == [20.0, 25.0]  # those ahead of the start
    np.testing.assert_allclose(r.waypoints.lateral_m[reached], -0.03, atol=1e-9)
