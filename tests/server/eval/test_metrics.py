"""Ground-truth metrics: known answers on synthetic paths and trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.eval.metrics import pooled
from server.services.ground_truth import (
    arclength,
    dedupe,
    odometric_to_path_s,
    project,
    stats,
    waypoint_distances,
    waypoint_errors,
)


def l_path(leg: float = 20.0, step: float = 0.05) -> np.ndarray:
    """x from 0 to `leg`, then a 90 deg left turn and `leg` up in y."""
    a = np.arange(0.0, leg, step)
    first = np.stack([a, np.zeros_like(a)], axis=1)
    second = np.stack([np.full_like(a, leg), a], axis=1)
    return np.concatenate([first, second, [[leg, leg]]])


def test_stats_known_answer_uses_absolute_values_and_population_std() -> None:
    s = stats([-3.0, 1.0, 2.0, math.nan])
    assert s.max == 3.0
    assert s.avg == pytest.approx(2.0)
    assert s.std == pytest.approx(math.sqrt((1 + 1 + 0) / 3))
    assert s.n == 3


def test_empty_stats_serialise_as_null() -> None:
    assert stats([]).to_json() == {"max": None, "avg": None, "std": None}
    assert stats([1.234, 5.0]).to_json() == {"max": 5.0, "avg": 3.12, "std": 1.88}


def test_pooled_concatenates_runs() -> None:
    assert pooled([[1.0, -2.0], [4.0]]).avg == pytest.approx(7.0 / 3)


def test_arclength_of_l_path() -> None:
    assert arclength(l_path())[-1] == pytest.approx(40.0)


def test_waypoints_skip_the_turn_and_the_start() -> None:
    wp = waypoint_distances(l_path(), 2.0, turn_half_window_m=2.0, max_turn_deg=20.0)
    assert wp[0] == pytest.approx(2.0)
    # the corner is at s = 20: candidates within 2 m of it see the 90 deg turn
    assert not np.any(np.abs(wp - 20.0) < 2.0 - 1e-9)
    assert 18.0 not in wp and 22.0 not in wp
    assert 16.0 in wp and 24.0 in wp
    assert wp[-1] <= 39.0


def test_bad_spacing_raises() -> None:
    with pytest.raises(ValueError, match="spacing"):
        waypoint_distances(l_path(), 0.0)


def test_project_signs_left_positive_and_follows_the_corner() -> None:
    path = l_path()
    pts = np.array([[5.0, 0.3], [10.0, -0.2], [19.8, 5.0], [20.4, 12.0]])
    prof = project(path, pts, ahead_m=50.0)
    np.testing.assert_allclose(prof.s_m, [5.0, 10.0, 25.0, 32.0], atol=1e-9)
    # on the second leg the path points +y, so left is -x: x = 19.8 is left (+0.2)
    np.testing.assert_allclose(prof.lateral_m, [0.3, -0.2, 0.2, -0.4], atol=1e-9)


def test_project_is_not_fooled_by_a_route_passing_near_itself() -> None:
    # out along y = 0 and back along y = 0.5: halfway back, the outbound leg is 0.5 m away
    out = np.stack([np.linspace(0, 20, 401), np.zeros(401)], axis=1)
    back = np.stack([np.linspace(20, 0, 401), np.full(401, 0.5)], axis=1)
    path = np.concatenate([out, [[20.0, 0.25]], back])
    traj = np.concatenate([out[::10], back[::10] + np.array([0.0, 0.1])])
    prof = project(path, traj)
    assert np.all(np.diff(prof.s_m) >= -1e-9)
    assert prof.s_m[-1] == pytest.approx(arclength(path)[-1], abs=0.05)


def test_waypoint_errors_known_offsets_and_estimates() -> None:
    path = l_path()
    # robot drives 10 cm right of the first leg then 5 cm left of the second leg
    xs = np.arange(0.0, 19.9, 0.1)
    ys = np.arange(0.1, 20.0, 0.1)
    traj = np.concatenate(
        [np.stack([xs, np.full_like(xs, -0.1)], 1), np.stack([np.full_like(ys, 19.95), ys], 1)]
    )
    prof = project(path, traj)
    estimate = prof.s_m + 0.07  # believes it is 7 cm further along
    errs = waypoint_errors(prof, [5.0, 10.0, 30.0], estimate)
    np.testing.assert_allclose(errs.lateral_m, [-0.1, -0.1, 0.05], atol=1e-9)
    np.testing.assert_allclose(errs.along_m, [0.07, 0.07, 0.07], atol=1e-9)
    assert errs.lateral_stats_cm().max == pytest.approx(10.0)


def test_unreached_waypoints_are_nan_and_do_not_count() -> None:
    path = l_path()
    traj = np.stack([np.arange(0.0, 12.0, 0.1), np.full(120, 0.02)], axis=1)
    errs = waypoint_errors(project(path, traj), [5.0, 10.0, 15.0, 30.0])
    assert list(errs.reached) == [True, True, False, False]
    assert errs.lateral_stats_cm().n == 2
    assert np.all(np.isnan(errs.along_m))


def test_far_crossings_do_not_count() -> None:
    path = l_path()
    traj = np.stack([np.arange(0.0, 12.0, 0.1), np.full(120, 6.0)], axis=1)
    errs = waypoint_errors(project(path, traj, back_m=50, ahead_m=50), [5.0], max_lateral_m=5)
    assert not errs.reached[0]


def test_odometric_to_path_s_rescales_and_extrapolates() -> None:
    odo = np.linspace(0.0, 10.2, 50)  # odometry over-reads by 2 %
    true = np.linspace(0.0, 10.0, 50)
    out = odometric_to_path_s(odo, true, [0.0, 5.1, 10.2, 10.71])
    np.testing.assert_allclose(out, [0.0, 5.0, 10.0, 10.5], atol=1e-9)


def test_dedupe_drops_stationary_samples() -> None:
    xy = np.array([[0, 0], [0, 0], [1, 0], [1, 0.0005], [2, 0]], dtype=float)
    assert dedupe(xy).shape == (3, 2)
    with pytest.raises(ValueError):
        dedupe(np.zeros((5, 2)))


@settings(max_examples=40, deadline=None)
@given(
    offset=st.floats(-1.0, 1.0),
    heading=st.floats(-math.pi, math.pi),
)
def test_lateral_of_a_parallel_line_is_the_offset_for_any_heading(
    offset: float, heading: float
) -> None:
    s = np.linspace(0.0, 30.0, 301)
    c, si = math.cos(heading), math.sin(heading)
    path = np.stack([s * c, s * si], axis=1)
    normal = np.array([-si, c])
    traj = path[::7] + offset * normal
    errs = waypoint_errors(project(path, traj), [5.0, 15.0, 25.0])
    np.testing.assert_allclose(errs.lateral_m, offset, atol=1e-6)
