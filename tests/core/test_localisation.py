"""Markov localisation along the route (Section IV-E)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from core.localisation import (
    Belief,
    estimate_distance_m,
    initial_belief,
    n_states_for,
    observe,
    predict,
    state_likelihood,
    window_size,
)
from core.params import LocalisationParams

F64 = NDArray[np.float64]

#: The paper's form: the observation at the state distances, the estimate at the mode (the
#: loop oracle's; the tests of our two options switch them on from here).
LP = LocalisationParams(observe_with_pending=False, estimate="mode")


# ----------------------------------------------------------------- loop-form oracle
def _kernel(sigma: float) -> list[float]:
    if sigma < 1e-6:
        return [1.0]
    r = max(1, math.ceil(3 * sigma))
    k = [math.exp(-0.5 * ((i - r) / sigma) ** 2) for i in range(2 * r + 1)]
    total = sum(k)
    return [v / total for v in k]


def _truncate(full: list[float], k: int) -> tuple[int, list[float]]:
    n = len(full)
    mode = max(range(n), key=lambda i: (full[i], -i))
    off = min(max(mode - k // 2, 0), n - k)
    win = full[off : off + k]
    total = sum(win)
    return off, [v / total for v in win]


class LoopFilter:
    """The same filter written as explicit loops over the whole route."""

    def __init__(self, length_m: float, params: LocalisationParams) -> None:
        self.sp = params.state_spacing_m
        self.n = math.floor(length_m / self.sp + 1e-9) + 1
        self.k = window_size(self.n, params)
        self.params = params
        self.full = [0.0] * self.n
        self.full[0] = 1.0
        self.off, _ = _truncate(self.full, self.k)
        self.pending = 0.0

    def predict(self, travel: float) -> None:
        self.pending += travel
        shift = int(self.pending / self.sp)
        if shift == 0:
            return
        self.pending -= shift * self.sp
        sigma = self.params.odometry_sigma_per_sqrt_m * math.sqrt(abs(shift) * self.sp) / self.sp
        ker = _kernel(sigma)
        r = len(ker) // 2
        new = [0.0] * self.n
        for i in range(self.n):
            if self.full[i] == 0.0:
                continue
            for t, w in enumerate(ker):
                j = min(max(i + shift + t - r, 0), self.n - 1)
                new[j] += self.full[i] * w
        self._set(new)

    def observe(self, ref_d: list[float], scores: list[float]) -> None:
        lo, hi = self.off, self.off + self.k
        s = []
        for i in range(lo, hi):
            d = i * self.sp
            if d <= ref_d[0]:
                s.append(max(scores[0], 0.0))
            elif d >= ref_d[-1]:
                s.append(max(scores[-1], 0.0))
            else:
                j = max(q for q in range(len(ref_d)) if ref_d[q] <= d)
                u = (d - ref_d[j]) / (ref_d[j + 1] - ref_d[j])
                s.append((1 - u) * max(scores[j], 0.0) + u * max(scores[j + 1], 0.0))
        s = [v**self.params.score_power for v in s]
        total = sum(s)
        if total > 0:
            lik = [v / total + self.params.observation_constant / self.k for v in s]
        else:
            lik = [1.0] * self.k
        z = sum(lik)
        new = [0.0] * self.n
        for i in range(lo, hi):
            new[i] = self.full[i] * lik[i - lo] / z
        self._set(new)

    def _set(self, new: list[float]) -> None:
        self.off, win = _truncate(new, self.k)
        self.full = [0.0] * self.n
        self.full[self.off : self.off + self.k] = win

    def window(self) -> np.ndarray:
        return np.array(self.full[self.off : self.off + self.k])


def test_loop_form_filter_equals_the_vectorised_filter() -> None:
    rng = np.random.default_rng(0)
    params = dataclasses.replace(LP, odometry_sigma_per_sqrt_m=0.08, score_power=3.0)
    length = 12.0
    loop = LoopFilter(length, params)
    belief = initial_belief(length, params)
    ref_d = list(np.arange(0.0, length + 1e-9, 0.35))
    for step in range(150):
        travel = float(rng.uniform(-0.05, 0.25))
        loop.predict(travel)
        belief = predict(belief, travel, params)
        if step % 2 == 0:
            centre = int(np.searchsorted(ref_d, belief.mode_distance_m()))
            lo = max(0, min(centre - 5, len(ref_d) - 11))
            refs = ref_d[lo : lo + 11]
            scores = list(rng.uniform(0.0, 1.0, len(refs)))
            loop.observe(refs, scores)
            belief = observe(belief, np.array(refs), np.array(scores), params)
        assert belief.offset == loop.off
        np.testing.assert_allclose(belief.p, loop.window(), rtol=1e-6, atol=1e-12)
        assert belief.pending_m == pytest.approx(loop.pending, abs=1e-12)


@given(
    st.lists(
        st.tuples(
            st.floats(-0.5, 1.0),
            st.lists(st.floats(-1.0, 2.0), min_size=11, max_size=11),
        ),
        min_size=1,
        max_size=40,
    )
)
@settings(max_examples=60, deadline=None)
def test_belief_stays_a_distribution(steps: list[tuple[float, list[float]]]) -> None:
    length = 8.0
    belief = initial_belief(length, LP)
    ref_d = np.linspace(0.0, length, 24)
    for travel, scores in steps:
        belief = predict(belief, travel, LP)
        centre = int(np.searchsorted(ref_d, belief.mode_distance_m()))
        lo = max(0, min(centre - 5, ref_d.shape[0] - 11))
        belief = observe(belief, ref_d[lo : lo + 11], np.array(scores), LP)
        assert np.all(belief.p >= 0.0)
        assert belief.p.sum() == pytest.approx(1.0, abs=1e-9)
        assert 0 <= belief.offset <= belief.n_states - belief.size
        assert abs(belief.pending_m) < belief.spacing_m


def test_prediction_waits_until_travel_exceeds_one_state() -> None:
    b0 = initial_belief(10.0, LP)
    b1 = predict(b0, 0.03, LP)
    b2 = predict(b1, 0.03, LP)
    assert b1.mode_index() == b2.mode_index() == 0
    np.testing.assert_array_equal(b2.p, b0.p)  # no blur either
    b3 = predict(b2, 0.03, LP)  # 9 cm > 7 cm: one state
    assert b3.mode_index() == 1 and b3.pending_m == pytest.approx(0.02)


def test_prediction_blurs_with_distance() -> None:
    params = dataclasses.replace(LP, odometry_sigma_per_sqrt_m=0.1)
    belief = initial_belief(20.0, params, start_distance_m=5.0)
    moved = predict(belief, 2.0, params)
    d = moved.distances_m()
    mean = float(np.dot(moved.p, d))
    std = math.sqrt(float(np.dot(moved.p, (d - mean) ** 2)))
    assert mean == pytest.approx(71 * 0.07 + 28 * 0.07, abs=1e-3)  # whole states of 7 cm
    assert std == pytest.approx(0.1 * math.sqrt(1.96), rel=0.05)


def test_window_size_and_cost_do_not_depend_on_route_length() -> None:
    short = initial_belief(50.0, LP)
    long = initial_belief(10_000.0, LP)
    assert short.size == long.size == 2 * math.ceil(LP.window_half_m / 0.07) + 1
    assert n_states_for(10_000.0, 0.07) == 142858
    far = predict(long, 5000.0, LP)
    assert far.size == long.size and far.mode_distance_m() == pytest.approx(5000.0, abs=0.07)


def test_observation_moves_the_belief_to_the_best_matching_references() -> None:
    belief = initial_belief(10.0, LP, start_distance_m=3.0)
    belief = Belief(belief.offset, np.full(belief.size, 1.0 / belief.size), 0.07, belief.n_states)
    ref_d = np.arange(1.5, 4.6, 0.35)
    scores = np.where(np.isclose(ref_d, 3.6), 0.9, 0.2)
    for _ in range(20):
        belief = observe(belief, ref_d, scores, LP)
    assert belief.mode_distance_m() == pytest.approx(3.6, abs=0.036)


@pytest.mark.parametrize("power", [1.0, 20.0])
def test_likelihood_normalise_plus_constant_renormalise(power: float) -> None:
    params = dataclasses.replace(LP, score_power=power)  # 1.0 = the paper's formula
    states = np.array([0.0, 0.07, 0.14, 0.21])
    lik = state_likelihood(states, np.array([0.0, 0.21]), np.array([0.0, 0.3]), params)
    s = np.array([0.0, 0.1, 0.2, 0.3]) ** power
    expected = s / s.sum() + params.observation_constant / 4
    np.testing.assert_allclose(lik, expected / expected.sum(), atol=1e-9)
    flat = state_likelihood(states, np.array([0.0, 0.21]), np.array([0.0, -1.0]), params)
    np.testing.assert_allclose(flat, 0.25)


def test_mass_past_the_route_end_stays_on_the_last_state() -> None:
    belief = initial_belief(1.0, LP, start_distance_m=0.9)
    moved = predict(belief, 3.0, LP)
    assert moved.mode_index() == moved.n_states - 1
    assert moved.p.sum() == pytest.approx(1.0)


def test_bad_input_is_rejected() -> None:
    belief = initial_belief(5.0, LP)
    with pytest.raises(ValueError, match="finite"):
        predict(belief, math.nan, LP)
    with pytest.raises(ValueError, match="positive"):
        initial_belief(0.0, LP)
    with pytest.raises(ValueError, match="equal"):
        observe(belief, np.array([0.0, 1.0]), np.array([1.0]), LP)


# ------------------------------------- the estimate and the pending travel (options of ours)
def test_the_estimate_is_the_mode_or_the_local_mean_plus_the_pending_travel() -> None:
    p = np.array([0.0, 0.1, 0.5, 0.3, 0.1])
    belief = Belief(offset=10, p=p, spacing_m=0.07, n_states=100, pending_m=0.02)
    mode = LP
    local = dataclasses.replace(LP, estimate="local_mean", estimate_radius_states=1)
    assert estimate_distance_m(belief, mode, 7.0) == pytest.approx(12 * 0.07 + 0.02)
    # states 11..13 weigh 0.1, 0.5, 0.3: index 10 + (0.1 * 1 + 0.5 * 2 + 0.3 * 3) / 0.9
    assert estimate_distance_m(belief, local, 7.0) == pytest.approx((10 + 2.0 / 0.9) * 0.07 + 0.02)
    whole = dataclasses.replace(local, estimate_radius_states=10)  # cut at the window
    assert estimate_distance_m(belief, whole, 7.0) == pytest.approx(
        (10 + float(np.dot(p, np.arange(5)))) * 0.07 + 0.02
    )
    assert estimate_distance_m(belief, local, 0.5) == 0.5  # clipped to the route
    behind = Belief(offset=0, p=np.array([1.0, 0.0]), spacing_m=0.07, n_states=2, pending_m=-0.03)
    assert estimate_distance_m(behind, local, 7.0) == 0.0


def test_the_local_mean_is_one_sided_at_the_route_ends() -> None:
    """Cut by the window there: it pulls the folded end state's mass back towards the route."""
    local = dataclasses.replace(LP, estimate="local_mean", estimate_radius_states=3)
    start = Belief(offset=0, p=np.array([0.6, 0.3, 0.1, 0.0]), spacing_m=0.1, n_states=50)
    assert estimate_distance_m(start, local, 5.0) == pytest.approx(0.05)  # 0.3 * 1 + 0.1 * 2
    end = Belief(offset=46, p=np.array([0.0, 0.1, 0.3, 0.6]), spacing_m=0.1, n_states=50)
    assert estimate_distance_m(end, local, 4.9) == pytest.approx(4.9 - 0.05)
    broken = Belief(offset=10, p=np.array([0.2, np.nan, 0.8]), spacing_m=0.1, n_states=50)
    assert estimate_distance_m(broken, local, 5.0) == broken.mode_distance_m()  # the mode


def test_observed_at_the_pending_travel_the_start_keeps_its_offset_from_its_state() -> None:
    both = dataclasses.replace(LP, observe_with_pending=True)
    belief = initial_belief(10.0, both, 3.61)
    assert belief.mode_distance_m() == pytest.approx(3.64)  # the nearest 7 cm state
    assert belief.pending_m == pytest.approx(-0.03)
    assert estimate_distance_m(belief, both, 10.0) == pytest.approx(3.61)
    assert initial_belief(10.0, LP, 3.61).pending_m == 0.0  # the paper's form: the state


def _filter_errors_cm(params: LocalisationParams, step_m: float, steps: int = 1200) -> F64:
    """Estimate minus truth (cm) of the filter driven along a 60 m route with references
    every 35 cm whose scores fall 3 % per reference spacing from the truth, the odometry
    reading 3 % long with 10 % noise per step (noisy steps and scores, seeded), after 100
    steps to settle."""
    rng = np.random.default_rng(0)
    length, refs = 60.0, np.arange(0.0, 60.0, 0.35)
    belief, x, errors = initial_belief(length, params, 1.0), 1.0, []
    for _ in range(steps):
        travel = step_m * (1.0 + 0.1 * rng.standard_normal())
        x += travel
        odometry = travel * (1.03 + 0.1 * rng.standard_normal())
        belief = predict(belief, odometry, params)
        c = int(np.searchsorted(refs, estimate_distance_m(belief, params, length)))
        lo, hi = max(0, c - 5), min(refs.shape[0], c + 6)
        scores = 0.8 - 0.03 * np.abs(refs[lo:hi] - x) / 0.35 + 0.002 * rng.standard_normal(hi - lo)
        belief = observe(belief, refs[lo:hi], scores, params)
        errors.append(estimate_distance_m(belief, params, length) - x)
    out: F64 = np.array(errors[100:]) * 100.0
    return out


@pytest.mark.parametrize("step_m", [0.015, 0.03])
def test_observing_at_the_pending_travel_removes_the_estimates_lead(step_m: float) -> None:
    """The belief stands for state + pending travel; observed at the bare states, a
    well-localised belief counts the pending travel twice and runs ahead."""
    off = _filter_errors_cm(LP, step_m)
    on = _filter_errors_cm(dataclasses.replace(LP, observe_with_pending=True), step_m)
    assert off.mean() > 3.0  # the lead of the old form: up to one state, ~half on average
    assert abs(on.mean()) < 1.5 and abs(on.mean()) < off.mean() / 3


def test_the_local_mean_does_not_jump_a_whole_state_between_steps() -> None:
    both = dataclasses.replace(LP, observe_with_pending=True)
    mode = _filter_errors_cm(both, 0.015)
    local = _filter_errors_cm(dataclasses.replace(both, estimate="local_mean"), 0.015)
    assert np.abs(np.diff(mode)).max() >= 6.9  # the 7 cm grid
    assert np.abs(np.diff(local)).max() < 3.5
    assert local.std() < mode.std() / 2 and abs(local.mean()) < 1.0


def test_bad_estimate_options_are_rejected() -> None:
    with pytest.raises(ValueError, match="estimate must be one of mode, local_mean"):
        LocalisationParams(estimate="median")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="estimate_radius_states"):
        LocalisationParams(estimate_radius_states=-1)
