"""The rear-parallax steering term (`core.parallax`, ours): known answers and closed loop."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.typing import NDArray

from core import parallax as par
from core.navigator import Navigator, StepDiagnostics
from core.params import NavParams, ParallaxParams
from core.references import ArraySource
from core.route import Route
from core.types import OdometryIncrement
from tests.core.synthetic import FeatureWorld

P = ParallaxParams()


def test_smoothing_is_exponential_in_distance() -> None:
    rate = 1.0 - math.exp(-0.1 / P.smoothing_m)
    assert par.smooth(0.0, [(0.04, 1.0)], 0.1, P) == pytest.approx(rate * 0.04)
    # A and B are mixed by their weights before smoothing
    assert par.smooth(0.0, [(0.02, 0.75), (0.06, 0.25)], 0.1, P) == pytest.approx(rate * 0.03)
    # standing still changes nothing; so do no, gated-out or NaN observations
    assert par.smooth(0.01, [(0.05, 1.0)], 0.0, P) == 0.01
    assert par.smooth(0.01, [], 0.2, P) == 0.01
    far = 0.01 + math.radians(P.gate_deg) * 1.01
    assert par.smooth(0.01, [(far, 1.0), (math.nan, 1.0)], 0.2, P) == 0.01
    assert par.smooth(0.01, [(0.05, 0.0)], 0.2, P) == 0.01


@given(
    theta=st.floats(-0.5, 0.5),
    parallax=st.floats(-0.5, 0.5),
    gain=st.floats(0.0, 4.0),
)
def test_steering_angle_adds_the_clipped_parallax(
    theta: float, parallax: float, gain: float
) -> None:
    params = replace(P, gain=gain)
    out = par.steering_angle(theta, parallax, params)
    limit = math.radians(P.max_deg)
    assert out == pytest.approx(theta + gain * min(max(parallax, -limit), limit))
    assert par.steering_angle(theta, parallax, replace(P, gain=0.0)) == theta


def test_bad_parameters_raise() -> None:
    for bad in ({"gain": -1.0}, {"rear_fov_deg": 200.0}, {"gate_deg": 0.0},
                {"smoothing_m": math.nan}, {"max_deg": -2.0}):
        with pytest.raises(ValueError, match="parallax"):
            ParallaxParams(**bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="no rear template"):
        par.rear_image_params(NavParams().image, 0.0)


def _step_at_reference(route: Route, pano: NDArray[np.uint8], params: NavParams) -> StepDiagnostics:
    nav = Navigator(route, params)
    state = nav.initial_state(route.distances_m[10])
    _, out = nav.step(state, pano, OdometryIncrement(0.05, 0.05, 0.0))
    return out.diagnostics


def test_a_rotation_has_no_parallax(world: FeatureWorld, route: Route) -> None:
    x = float(route.distances_m[10])
    d = _step_at_reference(route, world.panorama(x, 0.0, math.radians(3.0)), NavParams())
    assert abs(math.degrees(d.theta_a_rad)) == pytest.approx(3.0, abs=0.3)
    assert abs(math.degrees(d.parallax_a_rad)) < 0.3
    assert abs(math.degrees(d.parallax_b_rad)) < 0.5


@pytest.mark.parametrize("k", [-1, 1, 3])
def test_opposite_shifts_front_and_rear_are_measured_as_parallax(
    world: FeatureWorld, route: Route, k: int
) -> None:
    """Front half turned by +k px, rear half by -k px: the front shift is k px and the
    parallax (front minus rear) twice that, with the front's sign."""
    x = float(route.distances_m[10])
    pano = world.panorama(x, 0.0, 0.0)
    w = pano.shape[1]
    front = np.roll(pano, k, axis=1)
    rear = np.roll(pano, -k, axis=1)
    cols = np.arange(w)
    is_front = np.abs(cols + 0.5 - w / 2) < w / 4  # column W/2 looks ahead
    mixed = np.where(is_front[None, :], front, rear)
    d = _step_at_reference(route, mixed, NavParams())
    dpp = 360.0 / w
    theta_f = math.degrees(d.theta_a_rad)
    assert abs(theta_f) == pytest.approx(abs(k) * dpp, abs=0.3)
    assert math.degrees(d.parallax_a_rad) == pytest.approx(2.0 * theta_f, abs=0.5)
    # one step of 5 cm moves the smoothed value part of the way (from 0), unless the
    # observation lies outside the gate; the steering angle follows
    rate = 1.0 - math.exp(-0.05 / P.smoothing_m)
    if abs(math.degrees(d.parallax_a_rad)) < P.gate_deg:
        assert d.parallax_rad == pytest.approx(rate * d.parallax_a_rad, rel=0.3)
    else:
        assert d.parallax_rad == 0.0
    assert d.steer_theta_rad == pytest.approx(d.theta_delta_rad + P.gain * d.parallax_rad)


def test_off_without_gain_rear_strips_or_for_the_baseline(
    world: FeatureWorld, route: Route
) -> None:
    x = float(route.distances_m[10])
    pano = world.panorama(x, 0.2, 0.0)
    for params, r in (
        (replace(NavParams(), parallax=ParallaxParams(gain=0.0)), route),
        (NavParams(), replace(route, references=ArraySource(route.strips), rear_fov_deg=0.0)),
        (NavParams(method="matsumoto"), route),
    ):
        d = _step_at_reference(r, pano, params)
        assert math.isnan(d.parallax_a_rad) and d.parallax_rad == 0.0
        assert d.steer_theta_rad == d.theta_delta_rad


def _lateral_after(world: FeatureWorld, route: Route, params: NavParams, metres: float) -> float:
    """Closed loop from 0.3 m left of the route: |lateral offset| after `metres` (m)."""
    nav = Navigator(route, params)
    state = nav.initial_state()
    x, y, th, v, w, dt = 0.0, 0.3, 0.0, 0.6, 0.0, 0.25
    for i in range(int(metres / (v * dt)) + 1):
        pano = world.panorama(x, y, th, rng=np.random.default_rng(i), noise=2.0)
        moved = v * dt if i else 0.0
        state, out = nav.step(state, pano, OdometryIncrement(moved, moved, w * dt if i else 0.0))
        v, w = out.command.v_mps, out.command.omega_radps
        th += w * dt
        x += v * dt * math.cos(th)
        y += v * dt * math.sin(th)
    return abs(y)


@pytest.mark.slow
def test_parallax_speeds_up_the_lateral_convergence(world: FeatureWorld, route: Route) -> None:
    eq16 = replace(NavParams(), parallax=ParallaxParams(gain=0.0))
    paper = _lateral_after(world, route, eq16, 6.0)
    ours = _lateral_after(world, route, NavParams(), 6.0)
    assert paper > 0.05  # the frontal template alone has not converged yet...
    assert ours < 0.6 * paper  # ...the parallax term closes much of the rest


def test_distance_since_the_last_turn() -> None:
    assert par.straight_after(math.inf, False, 0.1) == math.inf  # before the first turn
    assert par.straight_after(2.0, True, 0.1) == 0.0
    assert par.straight_after(2.0, False, -0.1) == pytest.approx(2.1)  # reversing counts
    assert par.straight_after(2.0, False, math.nan) == 2.0
    assert not par.measuring(P.resume_after_turn_m - 0.01, P)
    assert par.measuring(P.resume_after_turn_m, P) and par.measuring(math.inf, P)
    with pytest.raises(ValueError, match="resume_after_turn_m"):
        ParallaxParams(resume_after_turn_m=-1.0)


def test_a_sharp_turn_resets_the_parallax_until_past_the_turn(
    world: FeatureWorld, route: Route
) -> None:
    """Open loop 0.2 m left of the route through references flagged as a sharp turn: the
    parallax builds up before, is 0 and unmeasured in the turn and for
    `resume_after_turn_m` after it, then builds up again."""
    turn = np.zeros(route.n_references, dtype=bool)
    turn[10:13] = True
    turned = replace(route, sharp_turn=turn)
    params = replace(NavParams(), parallax=ParallaxParams(resume_after_turn_m=2.0))
    nav = Navigator(turned, params)
    state = nav.initial_state()
    turn_end_m = float(route.distances_m[13])
    phases: dict[str, list[StepDiagnostics]] = {"before": [], "turn": [], "blank": [], "after": []}
    step_m = 0.05
    for i in range(int(9.0 / step_m)):
        x = i * step_m
        moved = step_m if i else 0.0
        odom = OdometryIncrement(moved, moved, 0.0)
        state, out = nav.step(state, world.panorama(x, 0.2, 0.0), odom)
        d = out.diagnostics
        if d.sharp_turn:
            phases["turn"].append(d)
        elif x < turn_end_m - 0.5:
            phases["before"].append(d)
        elif x < turn_end_m + 1.8:
            phases["blank"].append(d)
        elif x > turn_end_m + 2.5:
            phases["after"].append(d)
    assert all(len(v) > 5 for v in phases.values()), {k: len(v) for k, v in phases.items()}
    assert abs(phases["before"][-1].parallax_rad) > math.radians(0.5)
    for d in phases["turn"] + phases["blank"]:
        assert d.parallax_rad == 0.0 and math.isnan(d.parallax_a_rad), d.distance_m
        assert d.steer_theta_rad == d.theta_delta_rad
    assert math.isfinite(phases["after"][0].parallax_a_rad)
    assert abs(phases["after"][-1].parallax_rad) > math.radians(0.5)
    assert np.sign(phases["after"][-1].parallax_rad) == np.sign(phases["before"][-1].parallax_rad)


@pytest.mark.parametrize("rear_rows", [0, 30])
def test_the_rear_template_ignores_the_ground_below_its_rows(
    world: FeatureWorld, route: Route, rear_rows: int
) -> None:
    """Noise on the rear ground (the robot's own shadow, say) beyond the normalisation's
    reach below `rear_rows` leaves the rear shift unchanged; with all rows it does not."""
    x = float(route.distances_m[10])
    pano = world.panorama(x, 0.1, 0.0)
    h, w = pano.shape
    cut = rear_rows + NavParams().image.patch_px // 2 if rear_rows else h // 2
    rear_cols = np.abs(np.arange(w) + 0.5 - w / 2) > w / 4
    noisy = pano.copy()
    rng = np.random.default_rng(1)
    noisy[cut:, rear_cols] = rng.integers(0, 256, (h - cut, int(rear_cols.sum())))
    params = replace(NavParams(), parallax=ParallaxParams(rear_rows=rear_rows))
    clean_d, noisy_d = (_step_at_reference(route, p, params) for p in (pano, noisy))
    rear_clean = clean_d.theta_a_rad - clean_d.parallax_a_rad
    rear_noisy = noisy_d.theta_a_rad - noisy_d.parallax_a_rad
    if rear_rows:
        assert rear_noisy == pytest.approx(rear_clean, abs=1e-6)
    else:
        assert abs(rear_noisy - rear_clean) > 1e-4
    with pytest.raises(ValueError, match="rear_rows"):
        ParallaxParams(rear_rows=-1)
