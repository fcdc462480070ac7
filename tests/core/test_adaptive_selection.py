"""`core.adaptive_selection`: references where the view changes, on synthetic worlds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.adaptive_selection import AdaptiveParams, select_adaptive
from core.params import NavParams, SelectionParams
from core.selection import TeachingLog, select_references
from tests.core.synthetic import FeatureWorld

PARAMS = NavParams()
STEP_M = 0.05


def _world(seed: int = 1) -> FeatureWorld:
    """Near features (0.6-1.5 m beside the path) along its first 6 m, far ones (8-25 m)
    all along 12 m: enclosed, then open."""
    rng = np.random.default_rng(seed)
    n_near, n_far = 60, 200
    x = np.concatenate([rng.uniform(0, 6, n_near), rng.uniform(-20, 32, n_far)])
    side = rng.choice([-1.0, 1.0], n_near + n_far)
    lateral = np.concatenate([rng.uniform(0.6, 1.5, n_near), rng.uniform(8, 25, n_far)])
    h = rng.uniform(0.5, 6.0, n_near + n_far)
    r = rng.uniform(0.05, 0.4, n_near + n_far)
    b = rng.uniform(-1.0, 1.0, n_near + n_far)
    return FeatureWorld(np.stack([x, side * lateral, h, r, b], axis=1))


def _log(world: FeatureWorld, length_m: float = 12.0) -> TeachingLog:
    x = np.arange(0.0, length_m + 1e-9, STEP_M)
    panos = np.stack([world.panorama(float(v), 0.0, 0.0) for v in x])
    zeros = np.zeros_like(x)
    return TeachingLog(
        panoramas=panos,
        poses=np.stack([x, zeros, zeros], axis=1),
        wheels=np.stack([x, x], axis=1),
        stamps=x / 0.5,
    )


@pytest.fixture(scope="module")
def log() -> TeachingLog:
    return _log(_world())


def test_references_are_dense_where_the_view_changes_fast_and_sparse_in_the_open(
    log: TeachingLog,
) -> None:
    noiseless = AdaptiveParams(min_similarity=0.8)  # the synthetic views match far better
    adaptive = select_adaptive(log, SelectionParams(), noiseless, PARAMS)
    fixed = select_references(log, SelectionParams())
    d = adaptive.distances_m
    enclosed = np.sum(d < 5.0) / 5.0  # references per metre
    open_space = np.sum((d >= 7.0) & (d < 12.0)) / 5.0
    print(f"\n{enclosed:.1f}/m enclosed, {open_space:.1f}/m open; fixed {fixed.count / 12:.1f}/m")
    assert enclosed > 1.5 * open_space
    assert enclosed > 1.0 / 0.35 and open_space < 1.0 / 0.35  # beside the paper's both ways
    assert adaptive.indices[0] == 0 and adaptive.indices[-1] == log.n_frames - 1
    gaps = np.diff(d[:-1])
    assert gaps.min() >= noiseless.min_separation_m - 1e-9
    assert gaps.max() <= noiseless.max_separation_m + 1e-9


def test_without_a_similarity_bound_it_is_the_fixed_selection_at_the_largest_spacing(
    log: TeachingLog,
) -> None:
    """Known answer: with a similarity threshold nothing falls below, the adaptive
    selection is the fixed one at `max_separation_m`."""
    never = AdaptiveParams(min_separation_m=0.1, max_separation_m=0.7, min_similarity=1e-9)
    adaptive = select_adaptive(log, SelectionParams(), never, PARAMS)
    fixed = select_references(log, SelectionParams(max_separation_m=0.7))
    assert np.array_equal(adaptive.indices, fixed.indices)
    assert np.array_equal(adaptive.sharp_turn, fixed.sharp_turn)


@settings(max_examples=15, deadline=None)
@given(
    min_sep=st.floats(0.05, 0.5),
    extra=st.floats(0.0, 1.0),
    similarity=st.floats(0.3, 0.99),
)
def test_property_spacing_stays_within_its_bounds(
    log: TeachingLog, min_sep: float, extra: float, similarity: float
) -> None:
    p = AdaptiveParams(min_separation_m=min_sep, max_separation_m=min_sep + extra,
                       min_similarity=similarity)  # fmt: skip
    sel = select_adaptive(log, SelectionParams(), p, PARAMS)
    gaps = np.diff(sel.distances_m[:-1])  # the last frame closes the route, whatever its gap
    assert gaps.min() >= p.min_separation_m - STEP_M * 1e-6 - 1e-9
    assert gaps.max() <= p.max_separation_m + STEP_M + 1e-9  # frames come every 5 cm


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="must not exceed"):
        AdaptiveParams(min_separation_m=1.0, max_separation_m=0.5)
    with pytest.raises(ValueError, match="min_similarity"):
        AdaptiveParams(min_similarity=1.0)
