"""Relative-orientation Kalman filter (Eq. 7, 10-15, Appendix A) and the steering law."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.orientation import (
    NO_OBSERVATION,
    Observation,
    OrientationEstimate,
    odometry_variance,
    predict,
    update,
)
from core.params import NavParams, OrientationParams, SteeringParams
from core.route import Route
from core.steering import add_curvature, integrate_bias, steering_command, turn_feedforward
from core.types import Twist

OP = OrientationParams()
SIMPLE = OrientationParams(modified_filter=False)

angles = st.floats(-0.6, 0.6)
variances = st.floats(1e-6, 0.05)
weights = st.floats(0.0, 1.0)


def test_prediction_is_eq_10_to_14() -> None:
    est = OrientationEstimate(0.1, 0.002)
    out = predict(est, 0.05, 0.02, 0.3, 0.4, OP)
    assert out.theta_rad == pytest.approx(0.1 + 0.05 - 0.02)
    assert out.var_rad2 == pytest.approx(0.002 + OP.alpha_m * (0.3 + 0.4) / OP.track_m**2)
    assert odometry_variance(-0.3, 0.4, OP) == odometry_variance(0.3, -0.4, OP)


def test_prediction_rejects_nan_odometry() -> None:
    with pytest.raises(ValueError, match="finite"):
        predict(OrientationEstimate(0.0, 0.01), math.nan, 0.0, 0.1, 0.1, OP)


def test_gate_is_chi_square_95_percent() -> None:
    assert OP.gate_chi2 == 3.84
    est = OrientationEstimate(0.0, 0.01)
    r = 0.01
    s = est.var_rad2 + r
    edge = math.sqrt(3.84 * s)
    inside = update(est, Observation(0.99 * edge, r), Observation(0.99 * edge, r), 0.5, OP)
    outside = update(est, Observation(1.01 * edge, r), Observation(1.01 * edge, r), 0.5, SIMPLE)
    assert inside.applied and inside.gate_a and inside.gate_b
    assert not outside.applied and not outside.gate_a


def test_gate_of_b_scales_by_u_not_one_minus_u() -> None:
    # u = 0.2: B carries weight 0.2, its gate is e_B^2 = u V_B^2 / S
    est = OrientationEstimate(0.0, 0.01)
    r = 0.01
    s = est.var_rad2 + r
    v_b = math.sqrt(3.84 * s / 0.5)  # u V^2/S = 0.2 * 2 * 3.84 < 3.84 < 0.8 * 2 * 3.84
    res = update(est, Observation(0.0, r), Observation(v_b, r), 0.2, OP)
    assert res.gate_a and res.gate_b
    assert res.e2_b == pytest.approx(0.2 * v_b**2 / s)


def test_both_accepted_equals_a_single_interpolated_observation() -> None:
    est = OrientationEstimate(0.05, 0.004)
    a, b, u = Observation(0.02, 0.001), Observation(0.08, 0.003), 0.3
    res = update(est, a, b, u, OP)
    r = (1 - u) * a.var_rad2 + u * b.var_rad2
    gain = est.var_rad2 / (est.var_rad2 + r)
    z = (1 - u) * a.theta_rad + u * b.theta_rad
    assert res.estimate.theta_rad == pytest.approx(0.05 + gain * (z - 0.05))
    assert res.estimate.var_rad2 == pytest.approx(est.var_rad2 * (1 - gain))
    same = update(est, a, b, u, SIMPLE)  # the unmodified filter agrees when both pass
    assert same.estimate.theta_rad == pytest.approx(res.estimate.theta_rad)


def test_appendix_a_rejects_a_and_b_independently() -> None:
    est = OrientationEstimate(0.0, 0.004)
    good, bad = Observation(0.03, 0.002), Observation(0.9, 0.002)
    only_a = update(est, good, bad, 0.4, OP)
    assert only_a.gate_a and not only_a.gate_b
    w_a = (1 - 0.4) * est.var_rad2 / (est.var_rad2 + good.var_rad2)
    assert only_a.estimate.theta_rad == pytest.approx(w_a * 0.03)
    assert only_a.estimate.var_rad2 == pytest.approx(est.var_rad2 * (1 - w_a))
    only_b = update(est, bad, good, 0.4, OP)
    w_b = 0.4 * est.var_rad2 / (est.var_rad2 + good.var_rad2)
    assert only_b.gate_b and not only_b.gate_a
    assert only_b.estimate.theta_rad == pytest.approx(w_b * 0.03)
    # the unmodified filter throws both away
    assert not update(est, good, bad, 0.4, SIMPLE).applied
    # a missing peak is a rejection, the other reference still counts
    assert update(est, NO_OBSERVATION, good, 0.4, OP).gate_b


@given(angles, variances, angles, variances, angles, variances, weights, st.booleans())
@settings(max_examples=200, deadline=None)
def test_variance_never_grows_on_update(
    theta: float, p: float, za: float, ra: float, zb: float, rb: float, u: float, mod: bool
) -> None:
    params = OrientationParams(modified_filter=mod)
    est = OrientationEstimate(theta, p)
    res = update(est, Observation(za, ra), Observation(zb, rb), u, params)
    assert res.estimate.var_rad2 <= p + 1e-15
    assert res.estimate.var_rad2 >= 0.0
    assert math.isfinite(res.estimate.theta_rad)


@given(angles, variances, angles, variances, angles, variances, weights)
@settings(max_examples=200, deadline=None)
def test_swapping_a_and_b_with_u_and_one_minus_u_gives_the_same_update(
    theta: float, p: float, za: float, ra: float, zb: float, rb: float, u: float
) -> None:
    est = OrientationEstimate(theta, p)
    one = update(est, Observation(za, ra), Observation(zb, rb), u, OP)
    two = update(est, Observation(zb, rb), Observation(za, ra), 1.0 - u, OP)
    assert one.estimate.theta_rad == pytest.approx(two.estimate.theta_rad, abs=1e-12)
    assert one.estimate.var_rad2 == pytest.approx(two.estimate.var_rad2, abs=1e-12)
    assert (one.gate_a, one.gate_b) == (two.gate_b, two.gate_a)


def test_update_rejects_u_outside_zero_one() -> None:
    with pytest.raises(ValueError, match="u must lie"):
        update(OrientationEstimate(0, 0.01), NO_OBSERVATION, NO_OBSERVATION, 1.5, OP)


# ------------------------------------------------------------------------- steering
SP = SteeringParams(integral_m=0.0)  # Eq. 16 alone
SPI = SteeringParams()  # the integral action on (the default, 10 m)


@given(st.floats(-3.0, 3.0), st.booleans())
@settings(max_examples=200, deadline=None)
def test_steering_is_odd_and_saturated(theta: float, sharp: bool) -> None:
    cmd = steering_command(theta, sharp, SP)
    mirrored = steering_command(-theta, sharp, SP)
    assert mirrored.omega_radps == -cmd.omega_radps
    assert abs(cmd.omega_radps) <= SP.omega_max_radps
    assert math.isfinite(cmd.omega_radps) and math.isfinite(cmd.v_mps)
    if abs(SP.gain * theta) <= SP.omega_max_radps:
        assert cmd.omega_radps == pytest.approx(-1.5 * theta)
    else:
        assert abs(cmd.omega_radps) == SP.omega_max_radps
    assert cmd.v_mps == (0.45 if sharp else 0.60)


def test_steering_turns_towards_the_route_and_respects_a_speed_limit() -> None:
    assert steering_command(0.1, False, SP).omega_radps < 0  # heading CCW of route -> CW
    assert steering_command(0.0, False, SP, speed_limit_mps=0.2).v_mps == 0.2
    with pytest.raises(ValueError, match="finite"):
        steering_command(math.nan, False, SP)


def test_turn_feedforward_adds_the_taught_turn_rate_times_the_speed() -> None:
    # a 1 m radius left turn (1 rad/m) at 0.45 m/s wants 0.45 rad/s on top of the law
    assert turn_feedforward(Twist(0.45, -0.1), 1.0) == Twist(0.45, pytest.approx(0.35))
    assert turn_feedforward(Twist(0.0, 0.2), 1.0) == Twist(0.0, 0.2)  # standing: none
    with pytest.raises(ValueError, match="finite"):
        turn_feedforward(Twist(0.3, 0.0), math.inf)


def test_add_curvature_is_omega_plus_v_times_curvature() -> None:
    assert add_curvature(Twist(0.6, 0.1), -0.05) == Twist(0.6, pytest.approx(0.07))
    assert add_curvature(Twist(0.0, 0.1), 1.0) == Twist(0.0, 0.1)  # standing: none
    with pytest.raises(ValueError, match="finite"):
        add_curvature(Twist(0.3, 0.0), math.nan)


def test_integral_bias_known_answer_band_saturation_and_clamp() -> None:
    # steer 1 deg over 6 cm: the demand -1.5 * 0.01745 / 0.6 rad/m, times 0.06 / 10
    steer = math.radians(1.0)
    expected = -1.5 * steer / 0.6 * 0.06 / SPI.integral_m
    assert SPI.integral_m == 10.0  # on by default
    assert integrate_bias(0.0, steer, 0.06, SPI) == pytest.approx(expected)
    assert integrate_bias(0.0, steer, -0.06, SPI) == pytest.approx(expected)  # |travel|
    assert integrate_bias(0.02, math.radians(3.5), 0.06, SPI) == 0.02  # outside the band
    saturating = SteeringParams(integral_m=10.0, omega_max_radps=0.01)
    assert integrate_bias(0.02, steer, 0.06, saturating) == 0.02  # P command saturated
    assert integrate_bias(0.099, -steer, 10.0, SPI) == SPI.integral_max_radpm
    assert integrate_bias(0.02, steer, 0.06, SteeringParams(integral_m=0.0)) == 0.0
    assert integrate_bias(0.02, math.nan, 0.06, SPI) == 0.02
    with pytest.raises(ValueError, match="integral_m"):
        SteeringParams(integral_m=-1.0)
    with pytest.raises(ValueError, match="integral_band_deg"):
        SteeringParams(integral_band_deg=0.0)


@given(st.floats(-0.2, 0.2), st.floats(-0.1, 0.1), st.floats(0.0, 0.5))
@settings(max_examples=200, deadline=None)
def test_integral_bias_is_odd_bounded_and_opposes_the_angle(
    bias: float, steer: float, travel: float
) -> None:
    bias = min(max(bias, -SPI.integral_max_radpm), SPI.integral_max_radpm)
    out = integrate_bias(bias, steer, travel, SPI)
    assert integrate_bias(-bias, -steer, travel, SPI) == pytest.approx(-out)
    assert abs(out) <= SPI.integral_max_radpm
    if steer > 0:
        assert out <= bias  # a CCW angle adds CW curvature, like the proportional term
    elif steer < 0:
        assert out >= bias


def _lateral_offset_under_imbalance(params: SteeringParams, metres: float) -> list[float]:
    """Lateral offset (m) along a straight route for a unicycle with a constant curvature
    disturbance (3 % slip on one wheel of a 0.5 m track: -0.06 rad/m), steered by the law
    on a steering angle that sees heading and offset (psi + 1.15 rad/m * y)."""
    dt, disturbance = 0.1, -0.06
    y, psi, bias = 0.0, 0.0, 0.0
    ys = []
    for _ in range(int(metres / (params.v_straight_mps * dt))):
        steer = psi + 1.15 * y
        command = add_curvature(steering_command(steer, False, params), bias)
        travel = command.v_mps * dt
        bias = integrate_bias(bias, steer, travel, params)
        psi += command.omega_radps * dt + disturbance * travel
        y += travel * math.sin(psi)
        ys.append(y)
    return ys


def test_integral_action_removes_the_steady_offset_of_a_wheel_imbalance() -> None:
    proportional = _lateral_offset_under_imbalance(SteeringParams(integral_m=0.0), 60.0)
    integral = _lateral_offset_under_imbalance(SPI, 60.0)
    # P alone: a steady offset y = disturbance * v / (kappa * 1.15) = 2.1 cm
    assert abs(proportional[-1]) == pytest.approx(0.06 * 0.6 / (1.5 * 1.15), rel=0.02)
    assert abs(integral[-1]) < 0.001
    assert max(abs(y) for y in integral) <= max(abs(y) for y in proportional) + 1e-9


def test_taught_turn_rate_of_a_route() -> None:
    d = np.linspace(0.0, 4.0, 41)
    theta = np.clip(d - 1.0, 0.0, math.pi / 2)  # straight 1 m, then 1 rad/m for ~1.57 m
    route = Route.from_panoramas(
        np.zeros((41, 8, 64), np.uint8), d, NavParams(), theta_rad=theta
    )
    assert route.turn_rate_at(0.5) == pytest.approx(0.0)
    assert route.turn_rate_at(1.8) == pytest.approx(1.0)
    assert route.turn_rate_at(3.5) == pytest.approx(0.0)
