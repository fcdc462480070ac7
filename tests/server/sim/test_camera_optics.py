"""Camera optics: exposure and white-balance drift, lens flare when the sun is in view, water
drops and dirt on the mirror; each off gives today's frame bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from core.camera import CameraModel
from core.types import Pose2D
from server.sim.camera_optics import OpticsEffects, drift
from server.sim.render import Renderer, RenderOptions
from server.sim.world import World

POSE = Pose2D(2.0, 0.0, 0.0)


def _clean(**optics: float) -> RenderOptions:
    return RenderOptions(noise=False, jpeg_quality=None, wobble_px=0.0,
                         optics=OpticsEffects(**optics))  # fmt: skip


def _ring(model: CameraModel) -> np.ndarray:
    """(480, 640) mask of the donut's pixels."""
    yy, xx = np.mgrid[0:480, 0:640]
    rho = np.hypot(xx - model.center_px[0], yy - model.center_px[1])
    return (rho > min(model.radius_px) + 2) & (rho < max(model.radius_px) - 2)


@pytest.mark.parametrize(
    "effect",
    [{"exposure_drift_stops": 0.0}, {"white_balance_drift": 0.0}, {"lens_flare": 0.0},
     {"mirror_drops": 0}, {"mirror_dirt": 0.0}],
)  # fmt: skip
def test_each_effect_at_zero_is_todays_frame(
    model: CameraModel, plaza: World, effect: dict[str, float]
) -> None:
    today = Renderer(plaza, model, "09:14-sunny", seed=1)
    off = Renderer(plaza, model, "09:14-sunny", seed=1, options=RenderOptions(
        optics=OpticsEffects(**effect)))  # fmt: skip
    for t in (0.0, 40.0):
        assert np.array_equal(today.render_raw(POSE, t), off.render_raw(POSE, t))


def test_drift_is_slow_seeded_and_bounded() -> None:
    t = np.arange(0.0, 600.0, 0.5)
    s = np.array([drift(ti, 3, 0) for ti in t])
    assert np.array_equal(s, [drift(ti, 3, 0) for ti in t])
    assert not np.allclose(s, [drift(ti, 4, 0) for ti in t])
    assert not np.allclose(s, [drift(ti, 3, 1) for ti in t])  # channels are independent
    assert np.abs(s).max() <= 1.0 and s.std() > 0.2
    assert np.abs(np.diff(s)).max() < 0.5 * 2 * np.pi / 17.0  # no faster than a 17 s period


def test_exposure_drift_brightens_and_darkens_the_frame(model: CameraModel, plaza: World) -> None:
    base = Renderer(plaza, model, "13:57-overcast", options=_clean())
    drifting = Renderer(plaza, model, "13:57-overcast", options=_clean(exposure_drift_stops=0.5))
    ring = _ring(model)
    t = np.arange(0.0, 120.0, 4.0)
    s = np.array([drift(ti, 0, 0) for ti in t])
    ratio = []
    for ti in t:
        base.reset_exposure()
        drifting.reset_exposure()
        a = base.render_raw(POSE, ti)[ring].mean()
        b = drifting.render_raw(POSE, ti)[ring].mean()
        ratio.append(b / a)
    ratio_a = np.asarray(ratio)
    assert ratio_a.max() > 1.08 and ratio_a.min() < 0.92
    assert np.corrcoef(ratio_a, s)[0, 1] > 0.95  # brighter exactly when the drift is up


def test_white_balance_drift_tints_the_frame(model: CameraModel, plaza: World) -> None:
    base = Renderer(plaza, model, "13:57-overcast", options=_clean())
    tinted = Renderer(plaza, model, "13:57-overcast", options=_clean(white_balance_drift=0.2))
    ring = _ring(model)
    t = max(np.arange(0.0, 120.0, 1.0), key=lambda ti: drift(ti, 0, 1) - drift(ti, 0, 2))
    a = base.render_raw(POSE, t)[ring].astype(np.float64).mean(axis=0)
    b = tinted.render_raw(POSE, t)[ring].astype(np.float64).mean(axis=0)
    assert (b[0] / b[2]) > 1.05 * (a[0] / a[2])  # bluer than the true colours (B, G, R)
    assert b[1] == pytest.approx(a[1], rel=0.03)  # green is the reference channel


def test_lens_flare_only_when_the_sun_is_in_view(model: CameraModel, plaza: World) -> None:
    ring = _ring(model)
    # 09:14: the sun 18 deg up, inside the mirror's -50..+20 deg
    low = Renderer(plaza, model, "09:14-sunny", options=_clean())
    flare = Renderer(plaza, model, "09:14-sunny", options=_clean(lens_flare=1.0))
    in_sun = Pose2D(10.0, -10.0, 0.0)  # open ground south of the buildings
    a, b = low.render_raw(in_sun), flare.render_raw(in_sun)
    lift = b.astype(np.float64) - a
    assert 8.0 < lift[ring].mean() < 25.0  # the veil
    assert lift[ring].max() >= 30.0  # and ghosts
    # at POSE the building north-east of it hides the sun: no flare
    assert np.array_equal(low.render_raw(POSE), flare.render_raw(POSE))
    # 12:37: the sun is 32 deg up, out of the mirror's view: no flare at all
    high = Renderer(plaza, model, "12:37-sunny", options=_clean())
    high_flare = Renderer(plaza, model, "12:37-sunny", options=_clean(lens_flare=1.0))
    assert np.array_equal(high.render_raw(POSE), high_flare.render_raw(POSE))


def test_mirror_drops_and_dirt_stay_on_the_mirror(model: CameraModel, plaza: World) -> None:
    ring = _ring(model)
    clean = Renderer(plaza, model, "13:57-overcast", options=_clean())
    wet = Renderer(plaza, model, "13:57-overcast", options=_clean(mirror_drops=12))
    dirty = Renderer(plaza, model, "13:57-overcast", options=_clean(mirror_dirt=1.0))
    changed = []
    for pose in (POSE, Pose2D(10.0, 3.0, 1.2)):
        for r in (clean, wet, dirty):
            r.reset_exposure()
        a = clean.render_raw(pose).astype(np.int16)
        changed.append(np.abs(wet.render_raw(pose) - a).max(axis=2) > 6)
        darker = a[ring].mean() - dirty.render_raw(pose)[ring].mean()
        assert 2.0 < darker < 25.0  # dirt dims (and hazes) the view
    assert 0.001 < changed[0][ring].mean() < 0.05  # a few drops, not the whole mirror
    overlap = (changed[0] & changed[1]).sum() / max(changed[0].sum(), 1)
    assert overlap > 0.5  # the drops stay put on the mirror as the robot moves
