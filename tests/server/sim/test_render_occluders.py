"""Occluders: pedestrians walk deterministically, the market appears only when enabled."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.camera import CameraModel
from core.types import Pose2D
from server.sim.occluders import Occluders, Pedestrian, crowd, market_stalls
from server.sim.render import Renderer, RenderOptions
from server.sim.world import World, build_world, point_segment_distances

QUIET = RenderOptions(noise=False, jpeg_quality=None, wobble_px=0.0)


@pytest.fixture(scope="module")
def campus() -> World:
    return build_world("campus", seed=0)


def test_pedestrian_walks_back_and_forth_at_its_speed() -> None:
    p = Pedestrian(a=(0.0, 0.0), b=(10.0, 0.0), offset_m=1.5, speed_mps=1.25, phase_s=0.0, person=0)
    assert p.position_at(0.0)[:2] == pytest.approx((0.0, 1.5))
    assert p.position_at(4.0)[:2] == pytest.approx((5.0, 1.5))
    assert p.position_at(8.0)[:2] == pytest.approx((10.0, 1.5))  # turns round at the end
    assert p.position_at(12.0)[:2] == pytest.approx((5.0, 1.5))
    assert p.position_at(3.3) == p.position_at(3.3)
    frames = {p.position_at(t)[2] for t in np.arange(0.0, 4.0, 0.1)}
    assert frames == {0, 1}  # the legs move


def test_crowd_is_seeded_and_keeps_off_the_centre_line(campus: World) -> None:
    a = crowd(campus, 12, seed=3, near=(0.0, 0.0), radius_m=40.0)
    assert a == crowd(campus, 12, seed=3, near=(0.0, 0.0), radius_m=40.0)
    assert a != crowd(campus, 12, seed=4, near=(0.0, 0.0), radius_m=40.0)
    assert len(a) == 12 and all(abs(p.offset_m) >= 1.0 for p in a)
    with pytest.raises(ValueError):
        crowd(campus, -1)


def test_pedestrian_ahead_occludes_only_its_bearing(model: CameraModel, campus: World) -> None:
    walker = Pedestrian(
        a=(3.0, 0.0), b=(3.0, 0.0), offset_m=0.0, speed_mps=0.0, phase_s=0.0, person=2
    )
    pose = Pose2D(0.0, 0.0, 0.0)
    empty = Renderer(campus, model, "12:37-sunny", options=QUIET).render_panorama(pose, grey=True)
    busy = Renderer(
        campus, model, "12:37-sunny", options=QUIET, occluders=Occluders(pedestrians=(walker,))
    ).render_panorama(pose, grey=True)
    diff = np.abs(empty.astype(int) - busy).max(axis=0)  # per column
    bearings = model.bearings_deg()
    half_width = math.degrees(math.atan(0.55 / 2 / 3.0))
    assert diff[np.abs(bearings) < half_width * 0.6].min() > 30  # the walker is there...
    # ...and elsewhere only the auto-exposure shifts a little
    assert diff[np.abs(bearings) > half_width + 2.0].max() <= 3


def test_walkers_move_between_frames(model: CameraModel, campus: World) -> None:
    people = crowd(campus, 10, seed=1, near=(0.0, 0.0), radius_m=25.0)
    r = Renderer(
        campus, model, "12:37-sunny", options=QUIET, occluders=Occluders(pedestrians=people)
    )
    pose = Pose2D(0.0, 0.0, 0.0)
    a, b = r.render_panorama(pose, 0.0), r.render_panorama(pose, 1.0)
    assert not np.array_equal(a, b)
    assert np.array_equal(a, r.render_panorama(pose, 0.0))


def test_market_is_absent_at_teaching_and_present_when_enabled(
    model: CameraModel, campus: World
) -> None:
    stalls, shoppers = market_stalls(campus)
    assert stalls.count >= 40 and len(shoppers) >= 5
    # the stalls leave the routes through the square clear
    for name in ("medium", "long"):
        pts = campus.routes[name].waypoints
        for x in np.arange(80.0, 125.0, 0.5):
            assert point_segment_distances(np.array([x, 0.0]), stalls.a, stalls.b).min() >= 1.5
        assert pts[0, 1] == 0.0
    pose = Pose2D(95.0, 0.0, 0.0)
    teaching = Renderer(campus, model, "12:37-sunny", options=QUIET)
    market = Renderer(campus, model, "12:37-sunny", options=QUIET, occluders=Occluders(market=True))
    assert teaching.world.walls.count == campus.walls.count
    a = teaching.render_panorama(pose, grey=True).astype(int)
    b = market.render_panorama(pose, grey=True).astype(int)
    changed = (np.abs(a - b) > 10).mean()
    assert changed > 0.15  # a large part of the view is different
    far = Pose2D(-40.0, 50.0, 0.0)  # far from the square: nothing changes
    assert np.array_equal(teaching.render_panorama(far), market.render_panorama(far))


def test_pedestrians_are_sonar_obstacles_where_they_walk(campus: World) -> None:
    people = crowd(campus, 5, seed=2)
    occ = Occluders(pedestrians=people)
    pos, radius = occ.obstacles_at(7.5)
    assert pos.shape == (5, 2) and np.all(radius > 0)
    for p, q in zip(people, pos, strict=True):
        assert tuple(q) == pytest.approx(p.position_at(7.5)[:2])
