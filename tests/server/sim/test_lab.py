"""The campus's laboratory (`server.sim.lab`): the long route ends inside, through a door,
a corridor and a cluttered hall under lamps, with the auto-gain lagging across the door."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from core.camera import CameraModel
from core.types import Pose2D
from server.sim.ceiling import ceiling_hits
from server.sim.collision import ContactChecker, world_obstacles
from server.sim.lab import (
    DOOR_HEIGHT_M,
    DOOR_WIDTH_M,
    DOOR_Y_M,
    FOOTPRINT_M,
    INTERIOR_RANGE_M,
    ROUTE_END_X_M,
)
from server.sim.render import Renderer, RenderOptions
from server.sim.terrain import TerrainParams, build_terrain
from server.sim.world import Roofs, World, build_world, point_segment_distances
from server.sim.world_change import WorldChange, changed_world

DOOR_X_M = FOOTPRINT_M[0]
QUIET = RenderOptions(noise=False, jpeg_quality=None, wobble_px=0.0)


@pytest.fixture(scope="module")
def lab_world() -> World:
    return build_world("campus", seed=0, indoor=True)


def _solid_distance(world: World, x: float, y: float) -> float:
    walls = world.walls.select(world.walls.solid)
    return float(point_segment_distances(np.array([x, y]), walls.a, walls.b).min())


def test_the_long_route_ends_inside_the_lab_through_its_door(lab_world: World) -> None:
    outdoors = build_world("campus", seed=0)
    long_route = lab_world.routes["long"]
    assert np.array_equal(long_route.waypoints, outdoors.routes["long"].waypoints)
    assert long_route.length_m == pytest.approx(732.0)
    end = long_route.waypoints[-1]
    assert lab_world.roofs.distance_m(*end) == 0.0  # indoors, under the ceiling
    assert outdoors.roofs.distance_m(*end) == math.inf  # the easy world has no interior
    assert lab_world.routes["lab"].length_m == pytest.approx(47.0)
    assert np.allclose(lab_world.routes["lab"].waypoints[-1], end)
    # through the 2 m door and corridor: 1 m to the jambs and the corridor's walls
    for x in np.arange(-30.0, ROUTE_END_X_M, 0.25):
        assert _solid_distance(lab_world, x, DOOR_Y_M) >= 0.8, x
    assert _solid_distance(lab_world, DOOR_X_M, DOOR_Y_M) == pytest.approx(1.0)
    assert _solid_distance(lab_world, DOOR_X_M + 4.0, DOOR_Y_M) == pytest.approx(1.0)
    # the hall is cluttered: furniture within 3 m of where the route ends
    assert _solid_distance(lab_world, ROUTE_END_X_M, DOOR_Y_M) < 3.0


def test_the_easy_world_keeps_its_closed_lab_and_outdoor_walls() -> None:
    w = build_world("campus", seed=0)
    assert w.roofs.count == 0 and "lab" not in w.routes
    assert not w.walls.indoor.any() and not w.walls.base.any() and not w.walls.view.any()
    assert w.lamp_bgr == (0.0, 0.0, 0.0)


def test_the_lab_is_solid_but_its_door_is_open(lab_world: World) -> None:
    walls, bills = lab_world.walls, lab_world.billboards
    solid = walls.solid
    checker = ContactChecker(
        world_obstacles(walls.a[solid], walls.b[solid], bills.pos, bills.radius)
    )
    for x in (DOOR_X_M - 0.5, DOOR_X_M, DOOR_X_M + 0.5, ROUTE_END_X_M):
        assert checker.contact(Pose2D(x, DOOR_Y_M, 0.0)) is None, x  # lintel, stand-in: open
    assert checker.contact(Pose2D(DOOR_X_M + 3.0, DOOR_Y_M + 0.9, 0.0)) is not None  # wall
    bench = int(np.flatnonzero(walls.material == lab_world.atlas.opaque_index["lab_bench"])[0])
    centre = (walls.a[bench] + walls.b[bench]) / 2
    normal = walls.normal[bench]
    on_it = centre - normal * 0.2  # 0.2 m into the bench
    assert checker.contact(Pose2D(float(on_it[0]), float(on_it[1]), 0.0)) is not None
    # the sonar sees down the corridor, not the doorway's stand-in or the lintel
    assert lab_world.range_at(DOOR_X_M - 1.0, DOOR_Y_M, 0.0, 100.0) > 8.0


def test_the_ceiling_is_met_above_the_walls_inside_the_roof_only() -> None:
    roofs = Roofs(np.array([[-5.0, -5.0, 5.0, 5.0]]), np.array([3.0]), np.array([7], np.int32))
    cos_phi = np.array([1.0, 0.0], np.float32)  # east, north
    sin_phi = np.array([0.0, 1.0], np.float32)
    tan_el = np.array([1.7 / 2.0, 1.7 / 10.0, 0.0], np.float32)  # hits at 2 m, 10 m, never
    depth = np.full((3, 2), np.inf, np.float32)
    depth[0, 1] = 1.5  # a wall nearer than the ceiling, looking north
    hits = ceiling_hits(roofs, 0.0, 0.0, cos_phi, sin_phi, tan_el, 1.3, depth)
    assert hits is not None
    assert hits.index.tolist() == [0]  # only east at 2 m: north is behind the wall,
    assert hits.t_m[0] == pytest.approx(2.0)  # 10 m is past the roof's edge
    assert (hits.x_m[0], hits.y_m[0]) == pytest.approx((2.0, 0.0))
    assert hits.material.tolist() == [7]
    far = np.full((3, 2), 99.0, np.float32)
    assert ceiling_hits(roofs, 20.0, 0.0, cos_phi, sin_phi, tan_el, 1.3, far) is None


def _top_blue_over_red(img: np.ndarray, rows: int = 4) -> float:
    top = img[:rows].reshape(-1, 3).astype(np.float64).mean(axis=0)
    return float(top[0] / max(top[2], 1.0))


def test_inside_a_ceiling_replaces_the_sky_and_the_lamps_do_not_follow_the_sun(
    lab_world: World, model: CameraModel
) -> None:
    hall = Pose2D(ROUTE_END_X_M, DOOR_Y_M, math.radians(90.0))  # facing the hall's north wall
    outside = Pose2D(-35.0, DOOR_Y_M, 0.0)
    no_roof = replace(lab_world, roofs=Roofs.empty())
    noon = Renderer(lab_world, model, "12:37-sunny", options=QUIET)
    late = Renderer(lab_world, model, "16:47-sunny", options=QUIET)  # low sun, same camera look
    sky = Renderer(no_roof, model, "12:37-sunny", options=QUIET).render_panorama(hall)
    inside_noon = noon.render_panorama(hall)
    assert _top_blue_over_red(sky) > 1.2  # the blue sky above the walls without a roof
    assert _top_blue_over_red(inside_noon) < 1.1  # the neutral ceiling with it
    # the lamps give the same hall at noon and late in the day; outside, the sun changes it
    indoor_change = np.abs(inside_noon.astype(int) - late.render_panorama(hall)).mean()
    outdoor_change = np.abs(
        noon.render_panorama(outside).astype(int) - late.render_panorama(outside)
    ).mean()
    assert indoor_change < 3.0 < 10.0 < outdoor_change


def test_the_auto_gain_lags_across_the_door(lab_world: World, model: CameraModel) -> None:
    renderer = Renderer(lab_world, model, "12:37-sunny", options=QUIET)
    gains: dict[float, float] = {}
    means: dict[float, float] = {}
    t_s = 0.0
    for x in np.arange(-30.0, -13.9, 0.15):  # 0.6 m/s at 4 frames/s
        frame = renderer.render_raw(Pose2D(float(x), DOOR_Y_M, 0.0), t_s)
        gains[round(float(x), 2)], means[round(float(x), 2)] = renderer.gain or 0.0, frame.mean()
        t_s += 0.25
    for _ in range(60):  # 15 s standing in the corridor's end
        frame = renderer.render_raw(Pose2D(-14.0, DOOR_Y_M, 0.0), t_s)
        t_s += 0.25
    settled_gain, settled_mean = renderer.gain or 0.0, frame.mean()
    outside_gain = gains[-30.0]
    assert settled_gain / outside_gain > 4.0  # indoors is over 2 stops darker
    half_way = math.sqrt(settled_gain * outside_gain)
    past_door = min(gains, key=lambda x: abs(x - (DOOR_X_M + 0.6)))  # 1 s past the door
    assert gains[past_door] < half_way  # still lagging
    assert means[past_door] < 0.8 * settled_mean  # so the view is dark


def test_from_afar_the_doorway_is_dark_not_a_hole(lab_world: World, model: CameraModel) -> None:
    far = DOOR_X_M - INTERIOR_RANGE_M - 8.0
    pano = Renderer(lab_world, model, "12:37-sunny", options=QUIET).render_panorama(
        Pose2D(far, DOOR_Y_M, 0.0), grey=True
    )
    lo, hi = model.elevation_deg
    el_deg = math.degrees(math.atan2(1.0 - 1.3, DOOR_X_M - far))  # 1 m up the door
    row = round((hi - el_deg) / (hi - lo) * model.height_px)
    col = model.width_px // 2  # straight ahead (DESIGN section 2: the centre column)
    px_per_deg = model.width_px / 360.0
    beside = round(8 * px_per_deg)
    door = float(pano[row, col])
    facade = float(np.mean([pano[row, col - beside], pano[row, col + beside]]))
    assert door < 0.5 * facade


def test_the_lab_floor_is_level_with_its_forecourt_and_nothing_is_parked_inside(
    lab_world: World,
) -> None:
    kerbs_only = TerrainParams(amplitude=1.0, slope_m=0.0, bump_m=0.0, rough_m=0.0)
    terrain = build_terrain(lab_world, kerbs_only, seed=0)
    assert terrain is not None

    def step(a: tuple[float, float], b: tuple[float, float]) -> float:
        return abs(float(terrain.height_at(*a)) - float(terrain.height_at(*b)))

    door = step((DOOR_X_M + 0.5, DOOR_Y_M), (DOOR_X_M - 0.5, DOOR_Y_M))
    path_edge = step((-30.0, DOOR_Y_M), (-30.0, DOOR_Y_M + 2.5))  # the path to the lab
    assert door < 0.002 and path_edge == pytest.approx(kerbs_only.kerb_m, abs=0.002)
    later = changed_world(lab_world, WorldChange(structure=1.0, seed=3))
    assert all(later.roofs.distance_m(*p) > 0 for p in later.billboards.pos)


def test_outdoor_walls_near_the_lab_take_no_lamp_light(
    lab_world: World, model: CameraModel
) -> None:
    """The lab's facade (and the ground before it) is lit as outdoors, however near the
    interior the camera is: only the interior takes lamp light."""
    pose = Pose2D(DOOR_X_M - 6.0, DOOR_Y_M, 0.0)
    no_roof = replace(lab_world, roofs=Roofs.empty())  # the interior never drawn
    with_lab = Renderer(lab_world, model, "17:57-dusk", options=QUIET)
    without = Renderer(no_roof, model, "17:57-dusk", options=QUIET)
    geom = with_lab._raw_geom  # white box: the linear radiance before the camera
    a = with_lab._render_linear(pose, 0.0, geom)
    b = without._render_linear(pose, 0.0, without._raw_geom)
    bearing = (np.arange(geom.width) + 0.5) * 360.0 / geom.width - 180.0  # 0 = ahead
    facade = (np.abs(bearing) > 20.0) & (np.abs(bearing) < 60.0)  # beside the door
    assert np.array_equal(a[:, facade], b[:, facade])
    assert not np.array_equal(a[:, np.abs(bearing) < 3.0], b[:, np.abs(bearing) < 3.0])


def test_the_doorway_shows_the_lab_and_no_sky_on_the_way_in(
    lab_world: World, model: CameraModel
) -> None:
    """Every ray through the doorway below its lintel ends inside the lab (its walls and
    furniture, the floor), from 25 m out to the door: nothing shows through the building."""
    renderer = Renderer(lab_world, model, "12:37-sunny", options=QUIET)
    lo, hi = model.elevation_deg
    px_per_deg = model.width_px / 360.0
    length = FOOTPRINT_M[2] - FOOTPRINT_M[0]
    for x in (DOOR_X_M - 25.0, DOOR_X_M - 13.0, DOOR_X_M - 6.0, DOOR_X_M - 2.0):
        d = DOOR_X_M - x
        depth = renderer.render_depth(Pose2D(x, DOOR_Y_M, 0.0))
        half_deg = math.degrees(math.atan2(DOOR_WIDTH_M / 2, d)) * 0.7
        centre = model.width_px / 2 - 0.5  # straight ahead
        reach = half_deg * px_per_deg
        cols = slice(math.ceil(centre - reach), math.floor(centre + reach) + 1)
        top = math.degrees(math.atan2(DOOR_HEIGHT_M * 0.9 - 1.3, d))  # under the lintel
        bottom = max(math.degrees(math.atan2(0.3 - 1.3, d)), lo)
        rows = slice(
            round((hi - top) / (hi - lo) * model.height_px),
            round((hi - bottom) / (hi - lo) * model.height_px),
        )
        seen = depth[rows, cols]
        assert seen.size and np.isfinite(seen).all(), x
        assert (seen > d).all() and (seen < d + length * 1.5).all(), x  # past the door
