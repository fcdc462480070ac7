"""`server.sim.clouds`: clouds that pass the sun during a run."""

from __future__ import annotations

import numpy as np
import pytest

from core.camera import CameraModel
from core.types import Pose2D
from server.sim.clouds import CloudShadows
from server.sim.render import Renderer, RenderOptions
from server.sim.world import World


def _factors(clouds: CloudShadows, seconds: float, dt: float = 0.5) -> np.ndarray:
    return np.array([clouds.sun_factor(t) for t in np.arange(0.0, seconds, dt)])


def test_a_clear_sky_lets_all_the_sun_through() -> None:
    assert np.all(_factors(CloudShadows(), 200.0) == 1.0)
    with pytest.raises(ValueError, match="cover"):
        CloudShadows(cover=1.2)


@pytest.mark.parametrize("cover", [0.2, 0.5])
def test_clouds_hide_the_sun_about_cover_of_the_time_and_change_smoothly(cover: float) -> None:
    clouds = CloudShadows(cover=cover, depth=0.8, period_s=40.0, seed=5)
    f = _factors(clouds, 40_000.0, dt=2.0)
    hidden = float(np.mean(f < 1.0 - 0.8 / 2))
    assert hidden == pytest.approx(cover, abs=0.06)
    assert f.min() == pytest.approx(0.2, abs=0.02) and f.max() == pytest.approx(1.0, abs=1e-3)
    steps = np.abs(np.diff(_factors(clouds, 400.0, dt=0.1)))
    assert steps.max() < 0.1  # cloud edges take seconds, not one frame
    passages = int(np.sum(np.diff((f < 0.6).astype(int)) == 1))
    assert 0.2 * 40_000 / 40.0 * cover < passages < 2 * 40_000 / 40.0  # ~ one per period
    assert np.array_equal(f, _factors(CloudShadows(cover=cover, seed=5), 40_000.0, dt=2.0))


def test_a_passing_cloud_softens_the_light_within_one_run(model: CameraModel, plaza: World) -> None:
    """The same place at two times of one run: under a cloud the sunlit ground and facades
    lose their contrast against the shadows; without clouds both frames are the same."""
    pose = Pose2D(30.0, -5.0, 0.0)  # on the gravel path, in the sun
    clouds = CloudShadows(cover=0.5, seed=1)
    f = _factors(clouds, 300.0)
    clear_t, covered_t = 0.5 * float(np.argmax(f)), 0.5 * float(np.argmin(f))
    cloudy = Renderer(plaza, model, "12:46-sunny", options=RenderOptions(clouds=clouds))
    sunny = Renderer(plaza, model, "12:46-sunny")
    assert np.array_equal(
        sunny.render_panorama(pose, clear_t, grey=True),
        sunny.render_panorama(pose, covered_t, grey=True),
    )
    clear = cloudy.render_panorama(pose, clear_t, grey=True).astype(float)
    covered = cloudy.render_panorama(pose, covered_t, grey=True).astype(float)
    below = slice(model.height_px // 2, None)  # the ground, where the shadows fall
    assert covered[below].std() < 0.8 * clear[below].std()
    assert covered[below].mean() < clear[below].mean() - 10  # darker than the sky above it
