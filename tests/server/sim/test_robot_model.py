"""SimRobotModel: limits, repeatable slip, radius error, determinism (pure, no I/O)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.types import Pose2D
from server.sim.robot_model import EFFECTIVE_TRACK_M, ROUGH_CELL_M, ModelLimits, SimRobotModel

DT = 0.01


def run(model: SimRobotModel, v: float, w: float, seconds: float) -> None:
    model.command(v, w)
    for _ in range(round(seconds / DT)):
        model.step(DT)


def gravel_patch(x: float, y: float) -> float:
    """5 % slip on a gravel patch 2 m <= x < 4 m, none elsewhere."""
    return 0.05 if 2.0 <= x < 4.0 else 0.0


def test_exact_odometry_without_noise_or_slip() -> None:
    model = SimRobotModel(encoder_noise_m=0.0)
    run(model, 0.5, 0.0, 3.0)
    run(model, 0.0, 0.5, 4.0)
    run(model, 0.3, 0.2, 3.0)
    run(model, 0.0, 0.0, 3.0)
    truth, odom = model.truth, model.odometry
    assert (odom.x_m, odom.y_m) == pytest.approx((truth.x_m, truth.y_m), abs=1e-9)
    assert math.remainder(odom.theta_rad - truth.theta_rad, 2 * math.pi) == pytest.approx(
        0, abs=1e-9
    )
    left, right = model.wheel_distances
    assert (right - left) / EFFECTIVE_TRACK_M == pytest.approx(odom.theta_rad, abs=1e-9)
    assert not model.moving


def test_acceleration_and_velocity_limits() -> None:
    lim = ModelLimits()
    model = SimRobotModel(encoder_noise_m=0.0, limits=lim)
    model.command(2.0, 5.0)  # far beyond the maxima
    assert model.state.v_cmd_mps == lim.max_speed_mps
    assert model.state.omega_cmd_radps == lim.max_turn_rate_radps
    speeds = [model.velocity]
    for _ in range(400):
        model.step(DT)
        speeds.append(model.velocity)
    for (v0, w0), (v1, w1) in itertools.pairwise(speeds):
        assert 0 <= v1 - v0 <= lim.accel_mps2 * DT + 1e-12
        assert 0 <= w1 - w0 <= lim.rot_accel_radps2 * DT + 1e-12
    assert speeds[-1] == pytest.approx((lim.max_speed_mps, lim.max_turn_rate_radps))
    # 0.75 m/s at 0.3 m/s^2 takes 2.5 s.
    assert speeds[249][0] < lim.max_speed_mps <= speeds[251][0] + 1e-12
    model.stop()
    before = model.velocity[0]
    model.step(DT)
    assert before - model.velocity[0] == pytest.approx(lim.decel_mps2 * DT)


def test_estop_decelerates_harder_than_stop() -> None:
    def stopping_distance(estop: bool) -> float:
        model = SimRobotModel(encoder_noise_m=0.0)
        run(model, 0.6, 0.0, 3.0)
        x0 = model.truth.x_m
        model.estop() if estop else model.stop()
        model.command(0.0, 0.0)  # a zero command keeps the emergency deceleration
        for _ in range(200):
            model.step(DT)
        assert not model.moving
        return model.truth.x_m - x0

    normal, emergency = stopping_distance(False), stopping_distance(True)
    assert normal == pytest.approx(0.6**2 / (2 * 0.6), rel=0.05)
    assert emergency == pytest.approx(0.6**2 / (2 * 3.0), rel=0.1)


def test_slip_loses_ground_travel_only_on_the_patch() -> None:
    model = SimRobotModel(encoder_noise_m=0.0, surface_fn=gravel_patch)
    run(model, 0.5, 0.0, 14.0)
    run(model, 0.0, 0.0, 2.0)
    travelled = model.truth.x_m
    reported = model.odometry.x_m
    assert reported - travelled == pytest.approx(0.05 * 2.0 / 0.95, rel=0.02)
    left_true, _ = model.truth_wheel_distances
    assert left_true == pytest.approx(travelled)


def test_slip_repeats_when_the_same_place_is_revisited() -> None:
    model = SimRobotModel(seed=5, surface_fn=gravel_patch)
    errors = []
    for _ in range(3):
        model.reset(Pose2D(0.0, 0.0, 0.0), reset_odometry=True)
        run(model, 0.5, 0.02, 12.0)
        run(model, 0.0, 0.0, 2.0)
        errors.append(model.odometry.x_m - model.truth.x_m)
    assert errors[0] > 0.09  # the patch cost ~10 cm of progress
    assert max(errors) - min(errors) < 0.01  # same place, same slip (only noise differs)


@dataclass(frozen=True)
class Surface:
    name: str
    slip: float


class GrassWorld:
    def surface_at(self, x_m: float, y_m: float) -> Surface:
        return Surface("grass", 0.06) if y_m > 1.0 else Surface("path", 0.0)


def test_world_surfaces_drive_the_slip() -> None:
    model = SimRobotModel(GrassWorld(), encoder_noise_m=0.0, pose=Pose2D(0.0, 2.0, 0.0))
    run(model, 0.5, 0.0, 6.0)
    run(model, 0.0, 0.0, 2.0)
    assert model.truth.x_m == pytest.approx(0.94 * model.odometry.x_m, rel=1e-6)
    assert model.state.slip == pytest.approx(0.06)


def test_wheel_radius_error_corrupts_odometry() -> None:
    model = SimRobotModel(encoder_noise_m=0.0, wheel_radius_error=(0.02, 0.0))
    run(model, 0.5, 0.0, 6.0)
    run(model, 0.0, 0.0, 2.0)
    left_true, right_true = model.truth_wheel_distances
    left, right = model.wheel_distances
    assert left == pytest.approx(1.02 * left_true) and right == pytest.approx(right_true)
    assert model.truth.theta_rad > 0.01  # the real left wheel is short: it veers left


def test_encoder_noise_is_seeded_and_grows_with_distance() -> None:
    def final(seed: int) -> Pose2D:
        model = SimRobotModel(seed=seed)
        run(model, 0.5, 0.1, 10.0)
        run(model, 0.0, 0.0, 2.0)
        return model.odometry

    assert final(1) == final(1)
    assert final(1) != final(2)
    model = SimRobotModel(seed=1)
    run(model, 0.5, 0.0, 10.0)
    left, right = model.wheel_distances
    lt, rt = model.truth_wheel_distances
    assert 0 < abs(left - lt) < 0.02 and 0 < abs(right - rt) < 0.02


commands = st.lists(
    st.tuples(
        st.floats(-1.5, 1.5),
        st.floats(-3.0, 3.0),
        st.integers(1, 60),
    ),
    min_size=1,
    max_size=8,
)


@settings(max_examples=40, deadline=None)
@given(sequence=commands, seed=st.integers(0, 2**16))
def test_property_deterministic_and_within_limits(
    sequence: list[tuple[float, float, int]], seed: int
) -> None:
    lim = ModelLimits()
    a = SimRobotModel(seed=seed, surface_fn=gravel_patch)
    b = SimRobotModel(seed=seed, surface_fn=gravel_patch)
    previous = a.velocity
    for v, w, steps in sequence:
        a.command(v, w)
        b.command(v, w)
        for _ in range(steps):
            a.step(DT)
            b.step(DT)
            vel = a.velocity
            assert abs(vel[0]) <= lim.max_speed_mps + 1e-12
            assert abs(vel[1]) <= lim.max_turn_rate_radps + 1e-12
            assert abs(vel[0] - previous[0]) <= max(lim.accel_mps2, lim.decel_mps2) * DT + 1e-12
            previous = vel
    assert a.state == b.state


def test_rough_ground_is_a_random_turn_disturbance_fixed_in_space() -> None:
    flat = SimRobotModel(encoder_noise_m=0.0)
    rough = SimRobotModel(encoder_noise_m=0.0, rough_slip=0.03, seed=4)
    for model in (flat, rough):
        run(model, 0.5, 0.0, 40.0)  # 20 m straight on the encoders
    assert flat.truth.theta_rad == 0.0 and rough.odometry == flat.odometry  # encoders agree
    # the true heading wanders: ~20 cells of differential slip, each turning ~0.03 rad
    assert abs(rough.truth.theta_rad) > 0.01
    left_true, right_true = rough.truth_wheel_distances
    left, right = rough.wheel_distances
    # half-normal losses: mean scale * sqrt(2 / pi) ~ 2.4 %, never a gain
    for true, reported in ((left_true, left), (right_true, right)):
        assert 0.0 < 1.0 - true / reported < 0.06
    assert left_true != right_true


def test_rough_ground_cells_depend_on_seed_and_place_only() -> None:
    a = SimRobotModel(rough_slip=0.02, seed=1)
    b = SimRobotModel(rough_slip=0.02, seed=1)
    c = SimRobotModel(rough_slip=0.02, seed=2)
    assert a.rough_slip_at(3.2, -1.7) == b.rough_slip_at(3.9, -1.1)  # same 1 m cell
    assert a.rough_slip_at(3.2, -1.7) != a.rough_slip_at(3.2 + ROUGH_CELL_M, -1.7)
    assert a.rough_slip_at(3.2, -1.7) != c.rough_slip_at(3.2, -1.7)
    draws = [a.rough_slip_at(float(i), 0.0) for i in range(400)]
    lefts = [d[0] for d in draws]
    assert min(lefts) >= 0.0 and sum(lefts) / len(lefts) == pytest.approx(
        0.02 * math.sqrt(2.0 / math.pi), rel=0.15
    )
    assert SimRobotModel().rough_slip_at(3.0, 3.0) == (0.0, 0.0)
    # revisiting a place repeats its slip: two passes over the same metres, same true path
    a.reset(Pose2D(0.0, 0.0, 0.0), reset_odometry=True)
    run(a, 0.5, 0.05, 10.0)
    first = a.truth
    a.reset(Pose2D(0.0, 0.0, 0.0), reset_odometry=True)
    run(a, 0.5, 0.05, 10.0)
    assert a.truth.x_m == pytest.approx(first.x_m, abs=0.01)
    assert a.truth.theta_rad == pytest.approx(first.theta_rad, abs=0.01)


def test_bad_input_is_rejected() -> None:
    for rough in (-0.01, 0.2, math.nan):
        with pytest.raises(ValueError, match="rough_slip"):
            SimRobotModel(rough_slip=rough)
    with pytest.raises(ValueError):
        SimRobotModel(encoder_noise_m=-1.0)
    with pytest.raises(ValueError):
        SimRobotModel().step(0.0)
    with pytest.raises(ValueError):
        SimRobotModel().command(math.inf, 0.0)
    with pytest.raises(ValueError):
        ModelLimits(accel_mps2=0.0)
