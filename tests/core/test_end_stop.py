"""`core.end_stop`: the smoothed estimate a run stops on, and the braking distance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.end_stop import EndApproach, approach, braking_m, end_reached


def test_braking_distance_known_answers() -> None:
    assert braking_m(0.0, 0.6, 0.1) == 0.0
    assert braking_m(0.15, 0.6, 0.1) == pytest.approx(0.015 + 0.01875)
    assert braking_m(0.6, 0.6, 0.0) == pytest.approx(0.3)  # v^2 / 2a
    assert braking_m(-0.2, 0.6, 0.1) == 0.0  # backing up never counts as going on
    with pytest.raises(ValueError):
        braking_m(0.1, 0.0, 0.1)
    with pytest.raises(ValueError):  # would switch the braking rule off (nan comparisons)
        braking_m(math.nan, 0.6, 0.1)


def test_the_first_step_starts_at_its_offset_and_standing_still_keeps_it() -> None:
    first = approach(None, 5.0, 0.02, 0.5)
    assert first == EndApproach(0.02, 4.98) and first.smoothed_m == pytest.approx(5.0)
    still = approach(first, 5.07, 0.0, 0.5)  # the estimate jumped, the wheels did not turn
    assert still.smoothed_m == pytest.approx(5.0)
    moved = approach(first, 5.07, 0.5, 0.5)  # half a metre on: the offset follows it
    # odometry 0.52 m, offset seen 5.07 - 0.52 = 4.55, weighted 1 - e^-1 over 0.5 m
    assert moved.odometric_m == pytest.approx(0.52)
    assert moved.offset_m == pytest.approx(4.98 + (1 - math.exp(-1.0)) * (4.55 - 4.98))
    with pytest.raises(ValueError):
        approach(first, math.nan, 0.01, 0.5)


@settings(max_examples=60, deadline=None)
@given(
    offset=st.floats(-3.0, 3.0),
    step=st.floats(0.005, 0.06),
    seed=st.integers(0, 2**31 - 1),
)
def test_the_smoothed_estimate_averages_out_a_grid_and_its_jumps(
    offset: float, step: float, seed: int
) -> None:
    """An estimate on a 7 cm grid with one-state jumps either way (and an odometry that
    reads `offset` short of it) is followed within 3 cm once 2 m are driven, where the raw
    estimate is off by up to 7 cm; the average of the smoothed error is within 1.5 cm."""
    rng = np.random.default_rng(seed)
    state = None
    true_m = 10.0
    errors = []
    for k in range(int(4.0 / step)):
        true_m += step
        jump = 0.07 * int(rng.integers(-1, 2)) if rng.random() < 0.1 else 0.0
        estimate = round(true_m / 0.07) * 0.07 + jump
        state = approach(state, estimate + offset, step, 0.5)
        if k * step > 2.0:
            errors.append(state.smoothed_m - offset - true_m)
    assert errors and max(abs(e) for e in errors) < 0.03
    assert abs(float(np.mean(errors))) < 0.015


def test_end_reached_by_the_smoothed_estimate_or_an_overrun() -> None:
    state = EndApproach(0.0, 9.95)  # smoothed 9.95 m
    kw = {"decel_mps2": 0.6, "latency_s": 0.1, "overrun_m": 0.15}
    assert not end_reached(state, 9.95, 10.0, v_mps=0.15, **kw)  # 5 cm short, 3.4 cm to stop
    assert end_reached(state, 9.95, 10.0, v_mps=0.3, **kw)  # 10.5 cm to stop at 0.3 m/s
    assert end_reached(state, 10.16, 10.0, v_mps=0.0, **kw)  # the estimate is past it
    assert not end_reached(state, 10.1, 10.0, v_mps=0.0, **kw)
