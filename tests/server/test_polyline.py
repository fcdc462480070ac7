"""`server.polyline.simplify`: Ramer-Douglas-Peucker within a tolerance, against a recursive
textbook version and by the property that defines it."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.polyline import simplify


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = 0.0 if not ab.any() else float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
    return float(np.hypot(*(p - (a + t * ab))))


def _textbook(points: list[np.ndarray], tol: float) -> list[np.ndarray]:
    """The recursive form, point by point (the slow oracle)."""
    if len(points) <= 2:
        return list(points)
    dists = [_segment_distance(p, points[0], points[-1]) for p in points[1:-1]]
    i = int(np.argmax(dists)) + 1
    if dists[i - 1] <= tol:
        return [points[0], points[-1]]
    return _textbook(points[: i + 1], tol)[:-1] + _textbook(points[i:], tol)


def _walk(seed: int, n: int, turn_rad: float = 0.15) -> np.ndarray:
    """A random walk of up to 8 cm steps whose heading changes by ~`turn_rad` a step."""
    rng = np.random.default_rng(seed)
    heading = np.cumsum(rng.normal(0.0, turn_rad, n))
    step = rng.uniform(0.0, 0.08, n)  # some steps ~0: repeated points
    return np.cumsum(np.column_stack([step * np.cos(heading), step * np.sin(heading)]), axis=0)


def test_a_straight_line_keeps_its_ends_and_a_corner_its_corner() -> None:
    line = np.column_stack([np.linspace(0.0, 10.0, 1001), np.zeros(1001)])
    np.testing.assert_array_equal(simplify(line, 0.01), line[[0, -1]])
    ell = np.vstack([line, np.column_stack([np.full(500, 10.0), np.linspace(0.02, 10.0, 500)])])
    np.testing.assert_array_equal(simplify(ell, 0.01), ell[[0, 1000, -1]])
    assert len(simplify(ell, 1e-9)) == 3  # collinear points go at any tolerance above rounding


@given(st.integers(0, 10_000), st.integers(3, 400), st.floats(0.0, 0.2))
@settings(max_examples=80, deadline=None)
def test_equal_to_the_recursive_form(seed: int, n: int, tol: float) -> None:
    pts = _walk(seed, n)
    expected = np.array(_textbook(list(pts), tol))
    np.testing.assert_array_equal(simplify(pts, tol), expected)


@given(st.integers(0, 10_000), st.integers(2, 600), st.floats(0.001, 0.3))
@settings(max_examples=80, deadline=None)
def test_every_dropped_point_lies_within_the_tolerance(seed: int, n: int, tol: float) -> None:
    pts = _walk(seed, n)
    out = simplify(pts, tol)
    kept = [int(np.flatnonzero((pts == q).all(axis=1))[0]) for q in out]
    assert kept[0] == 0 and np.array_equal(out[-1], pts[-1])
    assert kept == sorted(kept)  # a subset, in order
    for a, b in itertools.pairwise(kept):
        for p in pts[a + 1 : b]:
            assert _segment_distance(p, pts[a], pts[b]) <= tol + 1e-12


def test_a_long_route_is_few_points_and_no_recursion() -> None:
    pts = _walk(7, 200_000, turn_rad=0.003)  # ~8 km of 4 cm steps, gently winding
    out = simplify(pts, 0.01)  # far past the recursion limit in kept points and depth
    assert 2 < len(out) < len(pts) // 20
    assert math.isclose(float(np.hypot(*(out[-1] - pts[-1]))), 0.0)


@pytest.mark.parametrize(
    "points, tol",
    [(np.zeros((5, 3)), 0.01), (np.zeros(5), 0.01), (np.zeros((5, 2)), -1.0),
     (np.zeros((5, 2)), math.nan)],
)  # fmt: skip
def test_bad_input_is_a_clear_error(points: np.ndarray, tol: float) -> None:
    with pytest.raises(ValueError, match=r"points_xy|tolerance_m"):
        simplify(points, tol)
