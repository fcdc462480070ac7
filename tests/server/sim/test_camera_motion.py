"""Camera motion: tilt on the terrain, vibration at the speed's frequencies, motion blur and
rolling shutter; all off (or flat ground) gives today's frames bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.camera import CameraModel, build_unwarp_map
from core.image import unwarp
from core.types import Pose2D
from server.sim.camera_motion import VIBRATION_MODES, Motion, MotionEffects, MotionWarp
from server.sim.camera_optics import OpticsEffects
from server.sim.render import Renderer, RenderOptions
from server.sim.terrain import Terrain
from server.sim.world import World

CLEAN = RenderOptions(noise=False, jpeg_quality=None, wobble_px=0.0)


def _clean(**motion: float) -> RenderOptions:
    """Noise-free options with these `MotionEffects`."""
    return RenderOptions(noise=False, jpeg_quality=None, wobble_px=0.0,
                         motion=MotionEffects(**motion))  # fmt: skip
POSE = Pose2D(2.0, 0.0, 0.0)


def _grey(model: CameraModel, raw: np.ndarray) -> np.ndarray:
    return unwarp(raw, build_unwarp_map(model, raw.shape)).astype(np.float64)


def _shift(a: np.ndarray, b: np.ndarray, axis: int, max_px: float = 8.0) -> float:
    """The shift s (px, 0.1 steps) that best maps `a` onto `b`: b[i] ~ a[i - s] along `axis`
    (rows: interior rows only; columns: circular)."""
    best, best_s = math.inf, 0.0
    for s in np.arange(-max_px, max_px + 1e-9, 0.1):
        k = math.floor(s)
        f = s - k
        moved = (1 - f) * np.roll(a, k, axis=axis) + f * np.roll(a, k + 1, axis=axis)
        err = float(np.mean((moved - b)[10:-10] ** 2))
        if err < best:
            best, best_s = err, float(s)
    return best_s


def _band(img: np.ndarray, model: CameraModel, bearing_deg: float, half_deg: float) -> np.ndarray:
    d = (model.bearings_deg() - bearing_deg + 180.0) % 360.0 - 180.0
    return img[:, np.abs(d) <= half_deg]


def _drive(r: Renderer, v: float, w: float, n: int = 4, dt: float = 0.25) -> np.ndarray:
    """The last of `n` raw frames of a camera moving at (v m/s, w rad/s) from `POSE`."""
    x, y, th = POSE.x_m, POSE.y_m, POSE.theta_rad
    raw = r.render_raw(POSE, 0.0)
    for i in range(1, n):
        th += w * dt
        x, y = x + v * dt * math.cos(th), y + v * dt * math.sin(th)
        raw = r.render_raw(Pose2D(x, y, th), i * dt)
    return raw


def test_flat_ground_and_effects_off_are_todays_frames_bit_for_bit(
    model: CameraModel, plaza: World
) -> None:
    today = Renderer(plaza, model, "09:14-sunny", seed=2)
    off = RenderOptions(motion=MotionEffects(), optics=OpticsEffects())
    level = Renderer(plaza, model, "09:14-sunny", seed=2, options=off, terrain=Terrain.plane(0, 0))
    for v, w in ((0.6, 0.0), (0.3, 0.8)):
        assert np.array_equal(_drive(today, v, w), _drive(level, v, w))


def test_a_tilted_camera_shifts_the_horizon_by_the_tilt(model: CameraModel, plaza: World) -> None:
    grade_deg = 5.0
    flat = Renderer(plaza, model, "13:57-overcast", options=CLEAN)
    slope = Terrain.plane(math.tan(math.radians(grade_deg)), 0.0)
    tilted = Renderer(plaza, model, "13:57-overcast", options=CLEAN, terrain=slope)
    a, b = _grey(model, flat.render_raw(POSE)), _grey(model, tilted.render_raw(POSE))
    px_per_deg = model.height_px / (model.elevation_deg[1] - model.elevation_deg[0])
    # facing uphill the nose is up: the scene sinks ahead, rises behind, stays at the sides
    for bearing, expected in ((0.0, grade_deg), (180.0, -grade_deg), (90.0, 0.0), (-90.0, 0.0)):
        s = _shift(_band(a, model, bearing, 8), _band(b, model, bearing, 8), axis=0)
        assert s == pytest.approx(expected * px_per_deg, abs=0.6), bearing


def test_vibration_is_at_the_speeds_frequencies_and_grows_with_speed(model: CameraModel) -> None:
    warp = MotionWarp(
        MotionEffects(vibration_deg=0.3), model, width=90, height=20, el_top_deg=24,
        el_bot_deg=-54, raw_height_px=480, camera_height_m=1.3,
    )  # fmt: skip
    assert warp.vibration(Motion(0.0, 0.0, 5.0), 0.0) == (0.0, 0.0)
    fs, n = 50.0, 2000
    spectra = {}
    for v in (0.3, 0.6):
        t = np.arange(n) / fs
        pitch = np.array([warp.vibration(Motion(v, 0.0, v * ti), 0.0)[0] for ti in t])
        spectra[v] = (np.abs(np.fft.rfft(pitch)), float(np.std(pitch)))
    freqs = np.fft.rfftfreq(n, 1 / fs)
    for v, (spectrum, _) in spectra.items():
        peak = freqs[int(np.argmax(spectrum[1:])) + 1]
        assert peak == pytest.approx(v / VIBRATION_MODES[0][0], abs=0.05)  # wheel-turn frequency
    assert spectra[0.6][1] == pytest.approx(2 * spectra[0.3][1], rel=0.15)
    assert 0.05 < math.degrees(spectra[0.6][1]) < 0.3
    rough = np.std([warp.vibration(Motion(0.6, 0.0, 0.6 * i / fs), 1.0)[0] for i in range(n)])
    assert rough == pytest.approx(3 * spectra[0.6][1], rel=0.05)  # rough grass shakes more


def test_vibration_moves_the_moving_camera_only(model: CameraModel, plaza: World) -> None:
    still = Renderer(plaza, model, "13:57-overcast", options=CLEAN)
    moving = Renderer(plaza, model, "13:57-overcast", options=_clean(vibration_deg=0.5))
    assert np.array_equal(_drive(still, 0.0, 0.0), _drive(moving, 0.0, 0.0))  # at rest
    still.reset_exposure()
    moving.reset_exposure()
    a, b = _drive(still, 0.6, 0.0), _drive(moving, 0.6, 0.0)
    assert np.abs(a.astype(int) - b).mean() > 0.3


def _sharpness(img: np.ndarray, axis: int) -> float:
    return float(np.mean(np.abs(np.diff(img, axis=axis))))


def test_motion_blur_in_a_turn_smears_along_the_azimuth(model: CameraModel, plaza: World) -> None:
    sharp = Renderer(plaza, model, "13:57-overcast", options=CLEAN)
    blurry = Renderer(plaza, model, "13:57-overcast", options=_clean(exposure_s=0.04))
    a, b = _grey(model, _drive(sharp, 0.0, 1.5)), _grey(model, _drive(blurry, 0.0, 1.5))
    # 1.5 rad/s x 40 ms = 3.4 deg of smear: azimuth detail goes, elevation detail stays
    across = _sharpness(b, axis=1) / _sharpness(a, axis=1)
    along = _sharpness(b, axis=0) / _sharpness(a, axis=0)
    assert across < 0.75 and across < along - 0.1


def test_motion_blur_at_speed_smears_the_near_ground(model: CameraModel, plaza: World) -> None:
    sharp = Renderer(plaza, model, "13:57-overcast", options=CLEAN)
    blurry = Renderer(plaza, model, "13:57-overcast", options=_clean(exposure_s=0.05))
    a, b = _grey(model, _drive(sharp, 1.2, 0.0)), _grey(model, _drive(blurry, 1.2, 0.0))
    el = model.elevations_deg()
    near, far = el < -35.0, (el > -10.0) & (el < 0.0)
    near_loss = _sharpness(b[near], 0) / _sharpness(a[near], 0)
    far_loss = _sharpness(b[far], 0) / _sharpness(a[far], 0)
    assert near_loss < 0.95 and near_loss < far_loss


def test_rolling_shutter_skews_the_frame_ahead_against_behind(
    model: CameraModel, plaza: World
) -> None:
    glob = Renderer(plaza, model, "13:57-overcast", options=CLEAN)
    rolling = Renderer(plaza, model, "13:57-overcast", options=_clean(rolling_shutter_s=0.06))
    w = 1.5
    a, b = _grey(model, _drive(glob, 0.0, w)), _grey(model, _drive(rolling, 0.0, w))
    el = model.elevations_deg()
    rows = (el > -30.0) & (el < 10.0)
    ahead = _shift(_band(a[rows], model, 0, 40), _band(b[rows], model, 0, 40), axis=1, max_px=4)
    behind = _shift(
        _band(a[rows], model, 180, 40), _band(b[rows], model, 180, 40), axis=1, max_px=4
    )
    # ahead sits at the raw frame's top (read early), behind at its bottom (read late)
    assert ahead < -0.5 and behind > 0.5
    expected = math.degrees(w * 0.06) * 0.6  # the rows span ~0.6 of the frame's height
    assert behind - ahead == pytest.approx(expected, rel=0.5)


def test_the_speed_comes_from_consecutive_frames(model: CameraModel) -> None:
    warp = MotionWarp(
        MotionEffects(exposure_s=0.01), model, width=90, height=20, el_top_deg=24,
        el_bot_deg=-54, raw_height_px=480, camera_height_m=1.3,
    )  # fmt: skip
    assert warp.motion(Pose2D(0.0, 0.0, 0.0), 1.0) == Motion()  # the first frame: at rest
    m = warp.motion(Pose2D(0.15, 0.0, 0.1), 1.25)
    assert m.v_mps == pytest.approx(0.6, rel=0.01) and m.omega_radps == pytest.approx(0.4)
    assert warp.motion(Pose2D(0.15, 0.0, 0.1), 1.25) == m  # read again at the same moment
    jump = warp.motion(Pose2D(20.0, 0.0, 0.1), 1.5)  # a teleport is no motion
    assert (jump.v_mps, jump.omega_radps) == (0.0, 0.0) and jump.travelled_m == m.travelled_m
    back = warp.motion(Pose2D(20.1, 0.0, 0.1), 1.0)  # time went back (a new script epoch)
    assert (back.v_mps, back.omega_radps) == (0.0, 0.0)
