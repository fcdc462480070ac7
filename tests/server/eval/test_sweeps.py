"""Robustness sweeps: the breaking-point rule, the axis -> simulator mapping, the JSON, the CLI.

Pure tests on known data, plus the simulator objects the mapping builds (real `DisturbedSim`
stacks on the small plaza world, closed again without driving).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from server.cli import main
from server.eval.closed_loop import route_head, speed_params
from server.eval.disturbed_sim import CoverageScene, DisturbedSim, path_poses
from server.eval.experiments import (
    METHODS,
    Disturbance,
    Experiment,
    route_terrain,
    terrain_route,
    world_route,
)
from server.eval.results import ExperimentResult, Trace, dumps
from server.eval.sweep_run import SweepUnavailable, check_axes
from server.eval.sweeps import (
    AXES,
    BREAK_LATERAL_CM,
    P3AT_TOP_SPEED_MPS,
    SWEEP_CONDITION,
    Axis,
    SweepPoint,
    all_samples_cm,
    breaking_point,
    collect,
    missing_feature,
    parse_axes,
    sweep_doc,
    sweep_experiments,
)
from server.services.ground_truth import WaypointErrors, stats
from server.services.sample_errors import SampleErrors
from server.sim.world import build_world

# ------------------------------------------------------------------------------ the rule


def _point(value: float, method: str, completed: bool, max_cm: float) -> SweepPoint:
    return SweepPoint(value, method, completed, stats([max_cm / 2, max_cm]), {})


def test_breaking_point_is_the_first_value_that_fails_or_exceeds_the_limit() -> None:
    points = [
        _point(0.0, "zk", True, 3.0),
        _point(0.0, "matsumoto", True, 4.0),
        _point(1.0, "zk", True, BREAK_LATERAL_CM),  # at the limit: not broken
        _point(1.0, "matsumoto", False, 2.0),  # small error but did not complete
        _point(2.0, "zk", True, BREAK_LATERAL_CM + 0.1),
        _point(2.0, "matsumoto", True, 5.0),  # recovers later: still broke at 1
        _point(3.0, "zk", False, 80.0),
    ]
    assert breaking_point(points, "zk") == 2.0
    assert breaking_point(points, "matsumoto") == 1.0


def test_nothing_broke_gives_none_and_a_completed_run_without_errors_breaks() -> None:
    fine = [_point(v, "zk", True, 10.0) for v in (0.0, 0.5, 1.0)]
    assert breaking_point(fine, "zk") is None
    assert breaking_point(fine, "matsumoto") is None  # no points of that method
    unmeasured = SweepPoint(0.5, "zk", True, stats([]), {})
    assert unmeasured.broken
    assert breaking_point([fine[0], unmeasured, fine[2]], "zk") == 0.5


# ------------------------------------------------------------------------------ axes


def test_unknown_or_empty_axis_names_are_refused_with_the_list() -> None:
    with pytest.raises(ValueError, match=r"unknown sweep axis 'wind'.*occlusion, exposure"):
        parse_axes("speed,wind")
    with pytest.raises(ValueError, match="none given"):
        parse_axes(" , ")
    assert [a.name for a in parse_axes("speed, occlusion,speed")] == ["speed", "occlusion"]


@pytest.mark.parametrize("name", sorted(AXES))
def test_every_value_sets_the_parameter_its_axis_names(name: str) -> None:
    axis = AXES[name]
    field = {
        "occlusion": "occlusion",
        "exposure": "exposure_stops",
        "start_offset": "start_offset_m",
        "speed": "speed_mps",
        "structure": "structure",
        "season": "season",
    }.get(name)
    assert axis.values[0] == axis.quick_values[0] and len(axis.quick_values) <= 4
    assert list(axis.values) == sorted(axis.values)  # easiest first
    for value in axis.values:
        disturbance, corruption = axis.apply(value)
        if name == "terrain":  # taught and repeated on it: a route per value
            assert axis.route_at is not None and disturbance == Disturbance()
            assert route_terrain(axis.route_at("short", value)) == value
            assert world_route(axis.route_at("short", value)) == "short"
        elif field is None:  # odometry: the right wheel's radius, in percent
            assert disturbance == Disturbance()
            assert corruption.encoder_scale() == pytest.approx((1.0, 1.0 + value / 100))
        else:
            assert getattr(disturbance, field) == pytest.approx(value)
            assert corruption.is_identity
            others = {f: getattr(disturbance, f) for f in Disturbance.__slots__ if f != field}
            assert others == {f: getattr(Disturbance(), f) for f in others}


def test_sweep_experiments_pair_the_methods_at_every_value() -> None:
    experiments = sweep_experiments([AXES["exposure"], AXES["speed"]], quick=True)
    assert len(experiments) == 2 * 4 * len(METHODS)
    assert {e.route for e in experiments} == {"short"}
    assert {e.condition for e in experiments} == {SWEEP_CONDITION}
    speeds = [e.disturbance.speed_mps for e in experiments if e.name.startswith("sweep/speed/")]
    assert speeds[0] == 0.2 and speeds[-1] == P3AT_TOP_SPEED_MPS == 1.2
    assert [e.method for e in experiments[:2]] == list(METHODS)
    assert len({e.key for e in experiments}) == len(experiments)
    assert {e.route for e in sweep_experiments([AXES["odometry"]], quick=False)} == {"medium"}


def test_start_offset_moves_the_start_to_the_left_of_the_heading() -> None:
    left = Disturbance(start_offset_m=0.5)
    assert left.start_pose(1.0, 2.0, 0.0) == pytest.approx((1.0, 2.5, 0.0))
    assert left.start_pose(0.0, 0.0, 90.0) == pytest.approx((-0.5, 0.0, 90.0))
    assert Disturbance(start_offset_m=-0.5).start_pose(0.0, 0.0, 0.0) == pytest.approx(
        (0.0, -0.5, 0.0)
    )


def test_speed_keeps_the_papers_turn_ratio() -> None:
    steering = speed_params(1.2).steering
    assert steering.v_straight_mps == 1.2
    assert steering.v_turn_mps == pytest.approx(0.9)


def test_axes_the_simulator_lacks_name_the_missing_keyword() -> None:
    wind = _wind_axis()
    assert Disturbance(structure=0.5).sim_features() == {"scene_change": 0.5}
    assert missing_feature(wind, ["world_name", "wind_mps"]) is None
    assert "wind_mps" in (missing_feature(wind, ["world_name"]) or "")
    assert missing_feature(AXES["exposure"], []) is None
    check_axes([AXES["exposure"], AXES["structure"], AXES["season"], AXES["terrain"]])
    assert Disturbance(season=0.5).sim_features() == {"season": 0.5}
    with pytest.raises(SweepUnavailable, match=r"'wind'.*wind_mps"):
        check_axes([AXES["exposure"], wind])


def _wind_axis() -> Axis:
    """An axis for a simulator feature nobody built."""
    return Axis("wind", "m/s", "wind", (0.0, 1.0), (0.0, 1.0), AXES["exposure"].apply, "wind_mps")


def test_the_terrain_sweep_teaches_each_amplitude_on_its_own_ground() -> None:
    experiments = sweep_experiments([AXES["terrain"]], quick=True)
    routes = {e.route for e in experiments}
    assert routes == {terrain_route("short", v) for v in AXES["terrain"].quick_values}
    assert {route_terrain(r) for r in routes} == {0.0, 1.0, 2.0, 4.0}
    assert route_terrain("short") is None and world_route("medium+terrain0.5") == "medium"
    assert world_route(terrain_route("short+adaptive", 2.0)) == "short"  # the terrain goes last
    with pytest.raises(ValueError, match="terrain amplitude"):
        terrain_route("short", 9.0)
    for bad in ("short+terrain", "short+terrainnan", "short+terrain-3", "short+terrain2+adaptive"):
        with pytest.raises(ValueError, match="must end the name"):
            route_terrain(bad)


# ------------------------------------------------------------------------------ simulator


@pytest.fixture(scope="module")
def plaza() -> Any:
    return build_world("plaza", seed=0)


@contextmanager
def _sim(world: Any, **kwargs: Any) -> Iterator[DisturbedSim]:
    sim = DisturbedSim(world_name="plaza", world=world, condition="12:46-sunny", **kwargs)
    try:
        yield sim
    finally:
        sim.close()


def _pano(sim: DisturbedSim, pose: Any) -> np.ndarray[Any, Any]:
    return np.asarray(sim.camera.inner.renderer.render_panorama(pose, 0.0, grey=True))


def test_exposure_offsets_the_auto_gain_target(plaza: Any) -> None:
    pose = plaza.routes["short"].start_pose
    with _sim(plaza) as base, _sim(plaza, exposure_stops=1.0) as brighter:
        bias = [s.camera.inner.renderer.cond.exposure_bias for s in (base, brighter)]
        assert bias[1] == pytest.approx(bias[0] + 1.0)
        assert _pano(brighter, pose).mean() > _pano(base, pose).mean() + 10


def test_speed_raises_the_robots_limits_to_the_top_speed(plaza: Any) -> None:
    with _sim(plaza, max_speed_mps=P3AT_TOP_SPEED_MPS) as fast, _sim(plaza) as default:
        assert fast.model.limits.max_speed_mps == fast.robot.max_speed_mps == 1.2
        assert default.model.limits.max_speed_mps == default.robot.max_speed_mps == 0.75
    with pytest.raises(ValueError, match="max_speed_mps"):
        DisturbedSim(world_name="plaza", world=plaza, max_speed_mps=2.0)


def test_occlusion_people_cover_the_target_fraction(plaza: Any) -> None:
    path = route_head(plaza.routes["short"].waypoints, 5.0)
    scene = CoverageScene(plaza, _camera(), "12:46-sunny", seed=0)
    people, covered = scene.people_covering(path, 0.3)
    fewer, less = scene.people_covering(path, 0.15)
    assert 0.3 <= covered < 0.4 and 0.15 <= less < covered
    assert len(fewer) < len(people)
    assert scene.covered(people[:-1], path_poses(path)) < 0.3  # the fewest that reach it
    pose = path_poses(path)[3]
    with _sim(plaza, extra_people=people) as crowded, _sim(plaza) as empty:
        assert crowded.camera.inner.renderer.occluders.pedestrians[-len(people) :] == people
        changed = np.abs(_pano(crowded, pose).astype(int) - _pano(empty, pose)) > 3
        assert changed.mean() > 0.1


def _camera() -> Any:
    from server.data import SIM_CAMERA_FILE
    from server.formats import read_camera_model

    return read_camera_model(SIM_CAMERA_FILE)


# ------------------------------------------------------------------------------ JSON


def _result(experiment: Experiment, lateral_cm: list[float], completed: bool) -> ExperimentResult:
    n = len(lateral_cm)
    s = np.linspace(0.0, 10.0, n)
    trace = Trace(np.arange(n, dtype=float), np.zeros((n, 2)), s, np.array(lateral_cm) / 100, s)
    samples = SampleErrors(max(lateral_cm), float(np.mean(lateral_cm)), 0.0, n, 0.0, math.nan, 0)
    empty = np.empty(0)
    return ExperimentResult(
        experiment,
        completed,
        "completed" if completed else "stopped",
        1.0 if completed else 0.5,
        None if completed else "localisation lost",
        WaypointErrors(empty, empty, empty),
        samples=samples,
        trace=trace,
        measured={"occlusion": 0.21},
    )


def test_the_json_has_the_issues_shape() -> None:
    axis = AXES["occlusion"]
    experiments = sweep_experiments([axis], quick=True)
    peaks = [3.0, 4.0, 10.0, 30.0, 26.0, 5.0, 8.0, 9.0]  # zk, matsumoto at 0, 0.2, 0.4, 0.6
    done = [True, True, True, True, True, False, True, True]
    results = [
        _result(e, [1.0, -peak, 2.0], completed=ok)
        for e, peak, ok in zip(experiments, peaks, done, strict=True)
    ]
    (sweep,) = collect([axis], results, quick=True)
    doc = json.loads(dumps(sweep_doc([sweep], seed=7)))
    assert doc["seed"] == 7 and len(doc["sweeps"]) == 1
    entry = doc["sweeps"][0]
    assert {"name", "unit", "points", "breaking_point"} <= set(entry)
    assert entry["name"] == "occlusion" and entry["unit"] == "fraction"
    assert len(entry["points"]) == 8
    first = entry["points"][0]
    assert {"value", "method", "completed", "lateral_cm"} <= set(first)
    assert set(first["lateral_cm"]) == {"max", "avg", "std"}
    assert (first["value"], first["method"], first["completed"]) == (0.0, "zk", True)
    assert first["lateral_cm"]["max"] == pytest.approx(3.0)  # |lateral| over all samples
    assert first["measured"] == {"occlusion": 0.21}
    # zk first exceeds 25 cm at 0.4; matsumoto at 0.2 (and fails to complete at 0.4)
    assert entry["breaking_point"] == {"zk": 0.4, "matsumoto": 0.2}


def test_all_samples_leave_out_the_start_of_a_run_that_started_off_the_path() -> None:
    (experiment,) = sweep_experiments([AXES["start_offset"]], quick=True)[:1]
    result = _result(experiment, [50.0, 40.0, 2.0, 1.0], completed=True)
    assert all_samples_cm(result).max == pytest.approx(50.0)
    skipped = SampleErrors(2.0, 1.5, 2.0, 2, 5.0, math.nan, 0)
    late = all_samples_cm(replace(result, samples=skipped))  # s = 0, 3.3, 6.7, 10 m
    assert late.max == pytest.approx(2.0) and late.n == 2


# ------------------------------------------------------------------------------ CLI


def test_cli_refuses_an_unknown_axis(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "--sweep", "occlusion,wind", "--json"]) == 2
    captured = capsys.readouterr()
    assert "unknown sweep axis 'wind'" in captured.err and captured.out == ""


def test_cli_refuses_an_axis_the_simulator_cannot_run(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(AXES, "wind", _wind_axis())
    assert main(["eval", "--sweep", "wind", "--quick"]) == 2
    err = capsys.readouterr().err
    assert "'wind'" in err and "wind_mps" in err
