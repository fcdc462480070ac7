"""Mirror fit: known answers on simulator renders, clear errors, real-image consistency."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from core.camera import CameraModel
from core.mirror_fit import (
    MirrorCropped,
    MirrorFitError,
    MirrorNotFound,
    circle_through,
    fit_circle,
    fit_mirror,
)
from core.types import Pose2D
from server.sim.render import Renderer, RenderOptions
from server.sim.world import World, build_world
from tests.conftest import SHARED_DIR, require_shared

REAL_DIR = SHARED_DIR / "data" / "real-omni"  # ../shared next to the repository


@pytest.fixture(scope="module")
def world() -> World:
    return build_world("plaza", 0)


_RENDERERS: dict[tuple[CameraModel, str], Renderer] = {}


def render(world: World, model: CameraModel, k: int = 0, cond: str = "12:37-sunny") -> np.ndarray:
    """A raw frame of `model` at the k-th pose (renderers are cached: baking takes time)."""
    renderer = _RENDERERS.get((model, cond))
    if renderer is None:
        renderer = _RENDERERS[model, cond] = Renderer(world, model, cond)
    return renderer.render_raw(Pose2D(1.5 * k, -0.5 * k, 0.4 * k), 0.3 * k)


def true_edges(model: CameraModel) -> tuple[float, float]:
    """Radii where the renderer's donut ends: the model's range widened by the margin."""
    lo, hi = model.elevation_deg
    per_deg = (model.radius_px[1] - model.radius_px[0]) / (hi - lo)
    margin = RenderOptions().margin_deg * per_deg
    return model.radius_px[0] - margin, model.radius_px[1] + margin


def test_circle_maths_known_answers() -> None:
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 2 * math.pi, 200)
    pts = np.stack([100 + 40 * np.cos(a), 50 + 40 * np.sin(a)], 1) + rng.normal(0, 0.2, (200, 2))
    cx, cy, r = fit_circle(pts)
    assert (cx, cy, r) == pytest.approx((100, 50, 40), abs=0.1)
    tri = np.array([[[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]], [[0, 0], [1, 1], [2, 2]]])
    out = circle_through(tri)
    assert out[0] == pytest.approx([0, 0, 1])
    assert np.isnan(out[1]).all()  # collinear


@pytest.mark.parametrize(
    ("center", "radii", "cond"),
    [
        ((322.0, 242.0), (62.0, 210.0), "12:37-sunny"),  # the simulator's camera file
        ((290.0, 258.0), (62.0, 210.0), "17:57-dusk"),  # centre moved off the image centre
        ((351.0, 229.5), (48.0, 196.0), "13:57-overcast"),  # other radii, half-pixel centre
    ],
)
def test_fit_recovers_the_simulated_mirror(
    world: World, center: tuple[float, float], radii: tuple[float, float], cond: str
) -> None:
    model = CameraModel(center_px=center, radius_px=radii)
    inner, outer = true_edges(model)
    frames = [render(world, model, k, cond) for k in range(2)]
    for frame in frames:  # each frame alone
        fit = fit_mirror([frame])
        assert abs(fit.center_px[0] - center[0]) <= 1.0
        assert abs(fit.center_px[1] - center[1]) <= 1.0
        assert abs(fit.radius_px[0] - inner) <= 2.0
        assert abs(fit.radius_px[1] - outer) <= 2.0
        assert fit.cue == "edges" and fit.residual_px < 1.0 and not fit.warnings
    both = fit_mirror(frames)
    assert both.frames_used == (0, 1) and both.disagreeing == ()
    assert math.dist(both.center_px, center) <= 1.0
    assert both.radius_px == pytest.approx((inner, outer), abs=2.0)


def test_a_frame_of_another_camera_is_reported_and_left_out(world: World) -> None:
    model = CameraModel()
    other = CameraModel(center_px=(300.0, 230.0))
    frames = [render(world, model, k) for k in range(3)] + [render(world, other, 3)]
    fit = fit_mirror(frames)
    assert fit.disagreeing == (3,) and fit.frames_used == (0, 1, 2)
    assert math.dist(fit.center_px, model.center_px) <= 1.0


def test_frames_that_all_disagree_are_an_error(world: World) -> None:
    frames = [render(world, CameraModel()), render(world, CameraModel(center_px=(300.0, 230.0)))]
    with pytest.raises(MirrorFitError, match="disagree"):
        fit_mirror(frames)


@pytest.mark.parametrize("kind", ["panorama", "noise", "flat", "stripes"])
def test_no_mirror_is_a_clear_error(world: World, kind: str) -> None:
    rng = np.random.default_rng(0)
    image = {
        "panorama": lambda: cv2.resize(
            Renderer(world, CameraModel(), "13:57-overcast").render_panorama(Pose2D(0, 0, 0)),
            (640, 480),
        ),
        "noise": lambda: rng.integers(0, 256, (480, 640), dtype=np.uint8),
        "flat": lambda: np.full((480, 640), 128, np.uint8),
        "stripes": lambda: np.tile((np.arange(640) // 16 % 2 * 200).astype(np.uint8), (480, 1)),
    }[kind]()
    with pytest.raises(MirrorNotFound, match="no mirror found"):
        fit_mirror([image])


def test_motion_cue_needs_frames_that_change(world: World) -> None:
    frame = render(world, CameraModel())
    with pytest.raises(MirrorNotFound, match="nothing changes"):
        fit_mirror([frame, frame, frame], cue="motion")
    with pytest.raises(MirrorFitError, match="at least 3 frames"):
        fit_mirror([frame, frame], cue="motion")


def test_cropped_mirror_is_a_clear_error(world: World) -> None:
    frame = render(world, CameraModel(center_px=(40.0, 240.0)))
    with pytest.raises(MirrorCropped, match="cropped"):
        fit_mirror([frame])


def test_frames_of_different_sizes_are_an_error(world: World) -> None:
    frame = render(world, CameraModel())
    with pytest.raises(MirrorFitError, match="differ in size"):
        fit_mirror([frame, frame[:400]])
    with pytest.raises(MirrorFitError, match="no frames"):
        fit_mirror([])
    with pytest.raises(ValueError, match="cue must be"):
        fit_mirror([frame], cue="colour")  # type: ignore[arg-type]


def test_real_frames_give_a_consistent_fit() -> None:
    """MiniOmni: one fixed camera, the scene changes. The rim is a faint line, so the fit
    uses the motion cue; halves of the frames must agree with all of them to 2 px."""
    require_shared(REAL_DIR)
    paths = sorted(REAL_DIR.glob("MiniOmni*.jpg"), key=lambda p: int(p.stem[8:]))
    frames = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
    assert len(frames) == 15
    whole = fit_mirror(frames, cue="motion")
    assert whole.cue == "motion" and len(whole.frames_used) == 15
    assert 340 < whole.center_px[0] < 390 and 200 < whole.center_px[1] < 250
    assert 20 < whole.radius_px[0] < whole.radius_px[1] <= whole.rim_radius_px
    for half in (frames[0::2], frames[1::2]):
        fit = fit_mirror(half, cue="motion")
        assert math.dist(fit.center_px, whole.center_px) <= 2.0
        assert fit.radius_px == pytest.approx(whole.radius_px, abs=2.0)
        assert fit.rim_radius_px == pytest.approx(whole.rim_radius_px, abs=2.0)
