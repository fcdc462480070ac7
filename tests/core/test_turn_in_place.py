"""Turning on the spot (`core.turn_in_place`): closed on a simulated odometry heading."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.turn_in_place import TurnParams, start_turn, turn_for, turn_step


def _turn(angle_rad: float, theta0: float, *, lag_steps: int = 1, dt: float = 0.1) -> tuple[
    float, int, float
]:
    """Turn a robot whose heading follows the command `lag_steps` control steps late;
    returns (angle turned, steps, largest |omega| commanded)."""
    params = TurnParams()
    state = start_turn(angle_rad, theta0, 0.0)
    theta, turned = theta0, 0.0
    pending = [0.0] * lag_steps
    fastest = 0.0
    for i in range(400):
        wrapped = math.remainder(theta, math.tau)  # odometry reports wrapped headings
        state, cmd, done = turn_step(state, wrapped, params)
        assert cmd.v_mps == 0.0  # on the spot
        if done:
            assert cmd.omega_radps == 0.0
            return turned, i, fastest
        fastest = max(fastest, abs(cmd.omega_radps))
        pending.append(cmd.omega_radps)
        omega = pending.pop(0)
        theta += omega * dt
        turned += omega * dt
    raise AssertionError("the turn never finished")


@settings(max_examples=60, deadline=None)
@given(
    angle=st.floats(-math.pi, math.pi).filter(lambda a: abs(a) > math.radians(3)),
    theta0=st.floats(-math.pi, math.pi),
)
def test_a_turn_ends_within_tolerance_across_the_heading_wrap(angle: float, theta0: float) -> None:
    turned, steps, fastest = _turn(angle, theta0)
    tolerance = math.radians(TurnParams().tolerance_deg)
    assert abs(turned - angle) <= tolerance + math.radians(1.0)  # one late step's overshoot
    assert fastest <= TurnParams().omega_max_radps + 1e-12
    # half a turn at 0.6 rad/s takes ~6 s (plus the slow end): within 10 s
    assert steps * 0.1 <= abs(angle) / TurnParams().omega_max_radps + 4.0


def test_a_half_turn_through_plus_minus_pi() -> None:
    turned, _, _ = _turn(math.pi, math.radians(170.0))  # ends near -10 deg, wrapped
    assert turned == pytest.approx(math.pi, abs=math.radians(3.0))
    turned, _, _ = _turn(-math.pi, math.radians(-170.0))
    assert turned == pytest.approx(-math.pi, abs=math.radians(3.0))


def test_the_turn_a_start_needs() -> None:
    assert turn_for(20.0, 30.0) == 0.0
    assert turn_for(-29.9, 30.0) == 0.0
    assert turn_for(45.0, 30.0) == pytest.approx(math.radians(-45.0))
    assert turn_for(-120.0, 30.0) == pytest.approx(math.radians(120.0))
    assert turn_for(190.0, 30.0) == pytest.approx(math.radians(170.0))  # the short way
    assert abs(turn_for(180.0, 30.0)) == pytest.approx(math.pi)


def test_bad_turns_are_refused() -> None:
    with pytest.raises(ValueError, match="half a turn"):
        start_turn(4.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="half a turn"):
        start_turn(math.nan, 0.0, 0.0)
    with pytest.raises(ValueError, match="omega_min"):
        TurnParams(omega_min_radps=1.0, omega_max_radps=0.5)
    with pytest.raises(ValueError, match=r"turn\.gain"):
        TurnParams(gain=0.0)
