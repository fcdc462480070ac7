"""Lateral error over every step and at turn exits (`server.services.sample_errors`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.services.ground_truth import Profile, project
from server.services.sample_errors import (
    START_SKIP_M,
    TURN_EXIT_M,
    sample_errors,
    sharp_turn_ends,
)

#: 10 m east, then 10 m north, then 10 m east again: two sharp corners, at 10 m and 20 m.
STAIRS = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [20.0, 10.0]])


def test_the_corners_of_a_polyline_are_where_its_sharp_turns_end() -> None:
    ends = sharp_turn_ends(STAIRS)
    assert ends == pytest.approx([10.0, 20.0], abs=0.3)


def test_a_straight_line_and_a_gentle_bend_have_no_sharp_turn() -> None:
    assert sharp_turn_ends(np.array([[0.0, 0.0], [30.0, 0.0]])).size == 0
    # 30 degrees over a 20 m arc: never 45 degrees within a 4 m window
    a = np.linspace(0.0, math.radians(30.0), 200)
    radius = 20.0 / math.radians(30.0)
    arc = np.c_[radius * np.sin(a), radius * (1.0 - np.cos(a))]
    assert sharp_turn_ends(arc).size == 0


def test_a_rounded_corner_ends_half_way_round() -> None:
    # 10 m east, a quarter circle of radius 2 m (3.14 m long), 10 m north
    a = np.linspace(0.0, math.pi / 2, 50)
    arc = np.c_[10.0 + 2.0 * np.sin(a), 2.0 * (1.0 - np.cos(a))]
    path = np.vstack([[0.0, 0.0], arc, [12.0, 12.0]])
    (end,) = sharp_turn_ends(path)
    assert end == pytest.approx(10.0 + math.pi / 2, abs=0.3)  # its exit includes the arc's end


def test_known_errors_over_every_step_and_at_the_turn_exits() -> None:
    s = np.arange(0.0, 30.0, 0.1)
    lateral = np.full(s.size, 0.02)  # 2 cm everywhere ...
    lateral[(s > 12.0) & (s < 13.0)] = -0.12  # ... 12 cm (to the right) 2-3 m after corner 1
    lateral[(s > 25.0) & (s < 26.0)] = 0.07  # 7 cm 5-6 m after corner 2
    lateral[(s > 1.0) & (s < 1.5)] = 0.04  # 4 cm at the start: on the path (< 5 cm)
    errors = sample_errors(STAIRS, Profile(s, lateral))
    assert errors.skipped_start_m == 0.0 and errors.steps == s.size
    assert errors.max_cm == pytest.approx(12.0)
    assert errors.avg_cm == pytest.approx(float(np.mean(np.abs(lateral))) * 100)
    assert errors.p95_cm == pytest.approx(float(np.percentile(np.abs(lateral), 95)) * 100)
    assert errors.turn_exit_max_cm == pytest.approx(12.0) and errors.turns == 2
    # the waypoint layout (every 10 m, none in turns) sees none of it
    assert not np.any((np.abs(s - 10.0) < 0.05) & (np.abs(lateral) > 0.02))


def test_only_the_ten_metres_after_a_turn_are_its_exit() -> None:
    s = np.arange(0.0, 30.0, 0.1)
    lateral = np.zeros(s.size)
    lateral[(s > 8.0) & (s < 9.5)] = 0.3  # before corner 1: not an exit
    errors = sample_errors(STAIRS, Profile(s, lateral))
    assert errors.turn_exit_max_cm == pytest.approx(0.0)
    assert errors.max_cm == pytest.approx(30.0)


def test_a_run_that_starts_off_the_path_leaves_out_its_first_five_metres() -> None:
    s = np.arange(2.0, 30.0, 0.1)
    lateral = 0.3 * np.exp(-(s - 2.0) / 1.5)  # starts 30 cm off, converges
    errors = sample_errors(STAIRS, Profile(s, lateral))
    assert errors.skipped_start_m == START_SKIP_M
    kept = np.abs(lateral[s >= 2.0 + START_SKIP_M - 1e-9])
    assert errors.steps == kept.size
    assert errors.max_cm == pytest.approx(float(kept.max()) * 100)
    assert errors.to_json()["lateral_all_cm"]["skipped_start_m"] == START_SKIP_M


def test_the_figures_from_a_projected_trajectory() -> None:
    """End to end through `project`: a trajectory 5 cm left of the first leg, then cutting
    the first corner by 40 cm."""
    first = np.c_[np.linspace(0.0, 9.0, 91), np.full(91, 0.05)]
    cut = np.c_[np.linspace(9.1, 9.6, 6), np.linspace(0.1, 0.6, 6)]
    rest = np.c_[np.full(90, 9.6), np.linspace(0.7, 9.6, 90)]
    errors = sample_errors(STAIRS, project(STAIRS, np.vstack([first, cut, rest])))
    assert errors.skipped_start_m == 0.0
    assert errors.turn_exit_max_cm == pytest.approx(40.0, abs=0.5)
    assert errors.max_cm >= errors.turn_exit_max_cm


def _slow_turn_exit_max(s: np.ndarray, lateral: np.ndarray, ends: np.ndarray) -> float:
    best = math.nan
    for si, li in zip(s, lateral, strict=True):
        if any(end < si <= end + TURN_EXIT_M for end in ends):
            best = abs(li) if math.isnan(best) else max(best, abs(li))
    return best * 100


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-0.5, 0.5, allow_nan=False), min_size=2, max_size=200),
    st.floats(0.0, 5.0),
)
def test_the_turn_exit_figure_matches_a_loop_and_bounds_hold(
    values: list[float], start_m: float
) -> None:
    lateral = np.array(values)
    s = start_m + np.linspace(0.0, 29.0 - start_m, lateral.size)
    errors = sample_errors(STAIRS, Profile(s, lateral))
    slow = _slow_turn_exit_max(s, lateral, sharp_turn_ends(STAIRS))
    if math.isnan(slow):
        assert math.isnan(errors.turn_exit_max_cm)
    else:
        assert errors.turn_exit_max_cm == pytest.approx(slow)
    if errors.steps:
        assert errors.avg_cm <= errors.max_cm + 1e-9 and errors.p95_cm <= errors.max_cm + 1e-9
    if errors.skipped_start_m == 0.0:
        assert errors.steps == lateral.size
        if not math.isnan(slow):
            assert errors.max_cm >= slow - 1e-9
