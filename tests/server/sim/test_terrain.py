"""Terrain: a seeded height field; the robot pitches and rolls over it and slips on rough grass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.types import Pose2D
from server.sim.robot_model import SimRobotModel
from server.sim.terrain import (
    FLAT,
    WHEEL_TRACK_M,
    WHEELBASE_M,
    Terrain,
    TerrainParams,
    build_terrain,
)
from server.sim.world import SURFACE_CODE, World

KERB_ONLY = TerrainParams(amplitude=1.0, slope_m=0.0, bump_m=0.0, rough_m=0.0, kerb_m=0.03)


def test_amplitude_zero_is_flat_ground(plaza: World) -> None:
    assert build_terrain(plaza, TerrainParams(), seed=0) is None
    model = SimRobotModel(plaza, pose=Pose2D(0.0, 0.0, 0.0))
    model.command(0.5, 0.2)
    for _ in range(50):
        model.step(0.02)
    assert model.state.attitude == FLAT


def test_the_height_field_is_seeded_and_scales_with_amplitude(plaza: World) -> None:
    one = build_terrain(plaza, TerrainParams(amplitude=1.0), seed=4)
    again = build_terrain(plaza, TerrainParams(amplitude=1.0), seed=4)
    two = build_terrain(plaza, TerrainParams(amplitude=2.0), seed=4)
    other = build_terrain(plaza, TerrainParams(amplitude=1.0), seed=5)
    assert one is not None and again is not None and two is not None and other is not None
    assert np.array_equal(one.height, again.height)
    assert np.allclose(two.height, 2.0 * one.height, atol=1e-6)
    assert not np.allclose(one.height, other.height, atol=1e-3)
    assert 0.1 < float(one.height.std()) < 0.5  # gentle slopes: decimetres over the world
    # paved surfaces stand a kerb above the grass beside them
    flat = build_terrain(plaza, KERB_ONLY, seed=0)
    assert flat is not None
    paved = (plaza.ground == SURFACE_CODE["path"]) | (plaza.ground == SURFACE_CODE["paving"])
    assert np.allclose(flat.height[paved], 0.03) and np.allclose(flat.height[~paved], 0.0)


def test_attitude_on_a_plane_is_its_grade() -> None:
    grade = math.tan(math.radians(4.0))
    plane = Terrain.plane(grade, 0.0)
    uphill = plane.attitude(Pose2D(0.0, 0.0, 0.0))  # facing +x: climbing, nose up
    assert math.degrees(uphill.pitch_rad) == pytest.approx(-4.0, abs=1e-6)
    assert uphill.roll_rad == pytest.approx(0.0, abs=1e-9)
    across = plane.attitude(Pose2D(0.0, 0.0, math.pi / 2))  # facing +y: the right side is higher
    assert math.degrees(across.roll_rad) == pytest.approx(-4.0, abs=1e-6)
    assert across.pitch_rad == pytest.approx(0.0, abs=1e-9)


def _kerb_crossing(plaza: World, terrain: Terrain, heading_rad: float) -> list[tuple[float, float]]:
    """(pitch, roll) log of a robot driving at 0.4 m/s off the plaza's path onto the grass."""
    start = plaza.routes["short"].start_pose  # on the path, heading +x
    model = SimRobotModel(
        plaza, pose=Pose2D(start.x_m + 5.0, start.y_m, heading_rad), terrain=terrain
    )
    model.command(0.4, 0.0)
    log = []
    for _ in range(400):  # 8 s
        s = model.step(0.02)
        log.append((s.attitude.pitch_rad, s.attitude.roll_rad))
    return log


def test_a_pose_log_over_a_kerb_shows_pitch_and_roll_transients(plaza: World) -> None:
    terrain = build_terrain(plaza, KERB_ONLY, seed=0)
    assert terrain is not None
    straight = np.degrees(np.asarray(_kerb_crossing(plaza, terrain, math.pi / 2)))
    # on the path and on the grass the robot stands level; off the kerb its nose dips
    assert np.allclose(straight[:3], 0.0) and np.allclose(straight[-3:], 0.0)
    full = math.degrees(math.atan(0.03 / WHEELBASE_M))
    assert straight[:, 0].max() == pytest.approx(full, abs=0.5)  # nose down (+), ~6.4 deg
    assert straight[:, 0].min() > -0.1 and np.abs(straight[:, 1]).max() < 0.1
    transient = np.count_nonzero(np.abs(straight[:, 0]) > 0.5) * 0.02 * 0.4
    assert 0.2 < transient < 0.7  # lasts the wheelbase plus the kerb's ramp (m)
    # driving off it at an angle rolls the robot too
    oblique = np.degrees(np.asarray(_kerb_crossing(plaza, terrain, math.radians(135.0))))
    assert np.abs(oblique[:, 1]).max() > 2.0 and oblique[:, 0].max() > 2.0


def test_rough_grass_makes_the_wheels_slip() -> None:
    n = 160
    rough = Terrain(
        np.zeros((n, n), np.float32), np.ones((n, n), np.float32), (-20.0, -20.0), 0.25,
        rough_slip=0.05,
    )  # fmt: skip
    runs = {}
    for name, terrain in (("smooth", None), ("rough", rough)):
        model = SimRobotModel(pose=Pose2D(-10.0, 0.0, 0.0), encoder_noise_m=0.0, terrain=terrain)
        model.command(0.5, 0.0)
        for _ in range(1000):
            model.step(0.02)
        runs[name] = model.state
    smooth, bumpy = runs["smooth"], runs["rough"]
    assert smooth.truth_left_m == pytest.approx(smooth.left_m)
    loss = 1.0 - (bumpy.truth_left_m + bumpy.truth_right_m) / (bumpy.left_m + bumpy.right_m)
    assert 0.01 < loss < 0.08  # half-normal of scale 5 %: mean 4 %
    assert abs(bumpy.truth.theta_rad) > 1e-3  # uneven slip turns the robot
    assert rough.slip_scale_at(0.0, 0.0) == pytest.approx(0.05)
    assert rough.slip_scale_at(100.0, 0.0) == 0.0  # off the grid: no rough ground


def test_the_attitude_agrees_with_the_vectorised_heights(plaza: World) -> None:
    terrain = build_terrain(plaza, TerrainParams(amplitude=1.0), seed=2)
    assert terrain is not None
    rng = np.random.default_rng(0)
    for x, y, th in rng.uniform((-40, -50, -3), (70, 60, 3), (50, 3)):
        pose = Pose2D(float(x), float(y), float(th))
        a = terrain.attitude(pose)
        c, s = math.cos(th), math.sin(th)
        fx = np.array([0.5, 0.5, -0.5, -0.5]) * WHEELBASE_M
        ly = np.array([0.5, -0.5, 0.5, -0.5]) * WHEEL_TRACK_M
        h = terrain.height_at(x + c * fx - s * ly, y + s * fx + c * ly)
        assert a.z_m == pytest.approx(h.mean(), abs=1e-9)
        assert a.pitch_rad == pytest.approx(math.atan2(h[2] + h[3] - h[0] - h[1], 2 * WHEELBASE_M))
