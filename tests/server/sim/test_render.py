"""The renderer: determinism, shapes, geometry through the donut round trip, lighting, gain lag."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.camera import CameraModel, build_unwarp_map
from core.icc import match_panoramas
from core.image import unwarp
from core.params import IccParams, ImageParams
from core.types import Pose2D
from server.sim.render import Renderer, RenderOptions
from server.sim.textures import build_atlas
from server.sim.world import Billboards, RoutePath, Walls, World, build_world


@pytest.fixture(scope="module")
def campus() -> World:
    return build_world("campus", seed=0)


def post_world(bearing_deg: float, dist_m: float = 10.0, height_m: float = 3.0) -> World:
    """An empty grass world with one dark 0.3 m square post at `bearing_deg` (clockwise) from +x."""
    atlas = build_atlas(0)
    ang = -math.radians(bearing_deg)  # clockwise bearing from a camera heading +x
    c = np.array([math.cos(ang), math.sin(ang)]) * dist_m
    h = 0.15
    offsets = np.array([(-h, -h), (h, -h), (h, h), (-h, h)])  # CCW
    corners = [c + o for o in offsets]
    walls = Walls.outdoor(
        a=np.array(corners),
        b=np.array(corners[1:] + corners[:1]),
        height=np.full(4, height_m),
        material=np.full(4, atlas.opaque_index["facade_glass"], np.int32),
        tile_m=np.tile([6.0, 3.6], (4, 1)),
        u0=np.zeros(4),
        double_sided=np.zeros(4, bool),
    )
    return World(
        name="post",
        seed=0,
        walls=walls,
        billboards=Billboards.empty(),
        ground=np.zeros((200, 200), np.uint8),
        ground_origin=(-25.0, -25.0),
        ground_res=0.25,
        skyline=np.full(256, math.tan(math.radians(0.3))),
        routes={"short": RoutePath("short", np.array([[0.0, 0.0], [1.0, 0.0]]))},
        squares={},
        footpaths=np.zeros((0, 2, 2)),
        atlas=atlas,
    )


def test_same_inputs_same_images_and_seed_changes_noise(model: CameraModel, campus: World) -> None:
    pose = Pose2D(3.0, 0.2, 0.1)
    a = Renderer(campus, model, "12:37-sunny", seed=5)
    b = Renderer(campus, model, "12:37-sunny", seed=5)
    c = Renderer(campus, model, "12:37-sunny", seed=6)
    frames_a = [a.render_raw(pose, t) for t in (0.0, 0.25, 0.5)]
    frames_b = [b.render_raw(pose, t) for t in (0.0, 0.25, 0.5)]
    for fa, fb in zip(frames_a, frames_b, strict=True):
        assert fa.shape == (480, 640, 3) and fa.dtype == np.uint8
        assert np.array_equal(fa, fb)
    assert not np.array_equal(frames_a[0], c.render_raw(pose, 0.0))
    pa = a.render_panorama(pose, 1.0)
    assert pa.shape == (70, 360, 3) and np.array_equal(pa, b.render_panorama(pose, 1.0))
    assert a.render_panorama(pose, grey=True).shape == (70, 360)


@pytest.mark.parametrize("bearing", [-135.0, -40.0, 0.0, 30.0, 95.0, 170.0])
def test_post_appears_at_its_bearing_after_donut_round_trip(
    model: CameraModel, bearing: float
) -> None:
    world = post_world(bearing)
    opts = RenderOptions(noise=False, jpeg_quality=None, wobble_px=0.0)
    r = Renderer(world, model, "13:57-overcast", options=opts)
    raw = r.render_raw(Pose2D(0.0, 0.0, 0.0))
    pano = unwarp(raw, build_unwarp_map(model, raw.shape)).astype(np.float64)
    direct = r.render_panorama(Pose2D(0.0, 0.0, 0.0), grey=True).astype(np.float64)
    el = model.elevations_deg()
    sky_rows = (el > 2.0) & (el < 8.0)  # above the far skyline, below the post's top
    for img in (pano, direct):
        dark = img[sky_rows].mean(axis=0)
        background = np.median(dark)
        cols = np.nonzero(dark < background - 40)[0]
        assert cols.size >= 1
        centre = np.angle(np.exp(1j * np.deg2rad(model.bearings_deg()[cols])).mean(), deg=True)
        assert abs((centre - bearing + 180) % 360 - 180) <= 1.0
        # the post's top edge: elevation atan((3 - 1.3) / 10) = 9.65 deg
        col = round((bearing + 180) * 360 / 360 - 0.5) % 360
        column = img[:, col]
        top_row = int(np.nonzero(column < np.median(img[:5]) - 40)[0][0])
        assert abs(el[top_row] - math.degrees(math.atan(1.7 / 10.0))) <= 1.5


@pytest.mark.parametrize(
    "cond", ["09:14-sunny", "10:20-partly-sunny", "13:57-overcast", "16:47-dusk", "17:57-dusk"]
)
def test_lighting_changes_the_image_but_icc_recovers_the_shift(
    model: CameraModel, campus: World, cond: str
) -> None:
    pose = Pose2D(100.0, 0.0, 0.0)  # the open square: sun and shadows change a lot
    um = build_unwarp_map(model, (480, 640))
    teach = Renderer(campus, model, "12:37-sunny", seed=1)
    other = Renderer(campus, model, cond, seed=2)
    ref = unwarp(teach.render_raw(pose, 0.0), um)
    cur_same_heading = unwarp(other.render_raw(pose, 0.0), um)
    diff = np.abs(ref.astype(np.float64) - cur_same_heading).mean()
    assert diff > 12.0  # the preset visibly changes the image (mean grey-level change)
    turned = Pose2D(pose.x_m, pose.y_m, math.radians(12.0))  # 12 deg CCW
    other.reset_exposure()
    cur = unwarp(other.render_raw(turned, 0.0), um)
    res = match_panoramas(ref, cur, ImageParams(), IccParams())
    assert res.shift_deg == pytest.approx(12.0, abs=1.0)


def test_auto_gain_lags_behind_a_change_of_scene(model: CameraModel, campus: World) -> None:
    r = Renderer(campus, model, "12:37-sunny")
    bright = Pose2D(40.0, -20.0, 0.0)  # open sunlit lawn
    dark = Pose2D(12.0, 4.0, math.pi / 2)  # against B1's shaded facade
    r.render_raw(bright, 0.0)
    g_bright = r.gain
    r.reset_exposure()
    r.render_raw(dark, 0.0)
    g_dark = r.gain
    assert g_bright is not None and g_dark is not None and g_dark > 1.3 * g_bright
    r.reset_exposure()
    r.render_raw(bright, 0.0)
    lagged = r.render_raw(dark, 0.1)
    assert r.gain == pytest.approx(g_bright, rel=0.15)
    r.render_raw(dark, 3.0)
    settled = r.render_raw(dark, 8.0)
    assert r.gain == pytest.approx(g_dark, rel=0.05)
    assert lagged.mean() < settled.mean() - 5


def test_invalid_inputs(model: CameraModel, campus: World) -> None:
    r = Renderer(campus, model, "12:37-sunny")
    with pytest.raises(ValueError):
        r.render_raw(Pose2D(math.nan, 0.0, 0.0))
    with pytest.raises(ValueError, match="HH:MM-sky"):
        Renderer(campus, model, "lunchtime")


def test_cast_shadows_follow_the_sun(model: CameraModel, campus: World) -> None:
    noon = Renderer(campus, model, "12:37-sunny")
    # the noon sun is in the north: B1 (x 0..24, y 5..26) shades the mall just south of it
    assert noon.sun_visibility(12.0, 1.0) < 0.2
    assert noon.sun_visibility(100.0, -15.0) > 0.9  # the open square
    morning = Renderer(campus, model, "09:14-sunny")  # low sun in the north-east: long shadows
    assert morning.sun_visibility(-2.0, 15.0) < 0.2  # just west of B1, in its shadow
    assert noon.sun_visibility(-2.0, 15.0) > 0.9  # lit at noon
    # a tree's shadow falls on the side away from the sun
    tree = next(
        p
        for p, c in zip(campus.billboards.pos, campus.billboards.crown, strict=True)
        if c[1] > 1.5 and p[1] < -12 and 5 < p[0] < 70
    )
    el = noon.cond.sun_elevation
    away = -np.array([math.cos(noon.cond.sun_azimuth), math.sin(noon.cond.sun_azimuth)])
    crown_z = campus.billboards.crown[np.nonzero((campus.billboards.pos == tree).all(1))[0][0], 0]
    spot = tree + away * crown_z / math.tan(el)
    assert noon.sun_visibility(*spot) < 0.6
    overcast = Renderer(campus, model, "13:57-overcast")
    assert overcast.sun_visibility(12.0, 1.0) == 1.0


def test_mirror_wobble_moves_the_donut(model: CameraModel) -> None:
    world = post_world(20.0)
    still = Renderer(
        world,
        model,
        "13:57-overcast",
        options=RenderOptions(noise=False, jpeg_quality=None, wobble_px=0.0),
    )
    shaky = Renderer(
        world,
        model,
        "13:57-overcast",
        options=RenderOptions(noise=False, jpeg_quality=None, wobble_px=1.5),
    )
    a = still.render_raw(Pose2D(0.0, 0.0, 0.0), 0.0).mean(axis=2)
    frames = [shaky.render_raw(Pose2D(0.0, 0.0, 0.0), t).mean(axis=2) for t in (0.0, 0.3, 0.6)]
    assert not np.array_equal(frames[0], frames[1])
    for b in frames:  # each frame is the still frame moved by less than 2 px
        errs = {
            (dx, dy): np.abs(a[60 - dy : 420 - dy, 120 - dx : 520 - dx] - b[60:420, 120:520]).mean()
            for dx in range(-3, 4)
            for dy in range(-3, 4)
        }
        dx, dy = min(errs, key=errs.__getitem__)
        assert max(abs(dx), abs(dy)) <= 2
