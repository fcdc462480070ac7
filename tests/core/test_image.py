"""Camera model, unwarping and patch normalisation."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.camera import CameraModel, build_unwarp_map
from core.image import (
    measurement_strip,
    normalise_patches,
    normalised_strip,
    preprocess,
    reference_template,
    strip_geometry,
    strip_source_cols,
    unwarp,
)
from core.params import ImageParams
from server.formats import read_camera_model


def _oracle_normalise(img: np.ndarray, patch: int, floor: float, wrap: bool) -> np.ndarray:
    """Explicit-loop patch normalisation (population sigma, existing pixels only)."""
    h, w = img.shape
    half = patch // 2
    a = img.astype(np.float64)
    out = np.zeros((h, w))
    for r in range(h):
        rows = list(range(max(0, r - half), min(h, r + half + 1)))
        for c in range(w):
            if wrap:
                cols = [(c + k) % w for k in range(-half, half + 1)]
            else:
                cols = list(range(max(0, c - half), min(w, c + half + 1)))
            win = a[np.ix_(rows, cols)]
            out[r, c] = (a[r, c] - win.mean()) / max(win.std(), floor)
    return out


@pytest.mark.parametrize("wrap", [True, False])
@pytest.mark.parametrize("patch", [3, 17])
def test_patch_normalisation_equals_explicit_loops(wrap: bool, patch: int) -> None:
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (23, 40), dtype=np.uint8)
    params = ImageParams(patch_px=patch)
    got = normalise_patches(img, params, wrap=wrap)
    assert got.dtype == np.float32 and got.shape == img.shape
    np.testing.assert_allclose(got, _oracle_normalise(img, patch, 1.0, wrap), atol=2e-5)


def test_box_sums_include_both_window_ends() -> None:
    # a single bright column: each window that contains it (both ends) must see it
    img = np.zeros((17, 60), np.uint8)
    img[:, 30] = 255
    out = normalise_patches(img, ImageParams(patch_px=17))
    np.testing.assert_allclose(out, _oracle_normalise(img, 17, 1.0, True), atol=2e-5)
    # pixel 8 columns left of the bright column still has it in its window -> negative
    assert out[8, 22] < 0 and out[8, 21] == pytest.approx(0.0, abs=1e-6)


@given(st.integers(0, 255), st.integers(17, 40), st.integers(20, 60))
@settings(max_examples=25, deadline=None)
def test_constant_images_normalise_to_zero_without_nan(value: int, h: int, w: int) -> None:
    img = np.full((h, w), value, np.uint8)
    out = normalise_patches(img, ImageParams())
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out, 0.0, atol=1e-5)


def test_normalised_output_is_lighting_invariant() -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(40, 120, (30, 90)).astype(np.uint8)
    brighter = (img.astype(np.int32) * 2 + 10).astype(np.uint8)  # gain and offset
    a = normalise_patches(img, ImageParams())
    b = normalise_patches(brighter, ImageParams())
    np.testing.assert_allclose(a, b, atol=1e-4)


@pytest.mark.parametrize(
    "bad, error",
    [
        (np.zeros((10, 40), np.float32), TypeError),
        (np.zeros((10, 40, 3), np.uint8), ValueError),
        (np.zeros((10, 10), np.uint8), ValueError),
        ([[1, 2], [3, 4]], TypeError),
    ],
)
def test_normalise_rejects_bad_input(bad: object, error: type[Exception]) -> None:
    with pytest.raises(error):
        normalise_patches(bad, ImageParams())  # type: ignore[arg-type]


def test_strip_path_equals_full_panorama_path() -> None:
    rng = np.random.default_rng(5)
    pano = cv2.GaussianBlur(rng.integers(0, 256, (70, 360)).astype(np.uint8), (0, 0), 1.5)
    p = ImageParams()
    full = measurement_strip(normalise_patches(pano, p), p)
    fast = normalised_strip(pano[:, strip_source_cols(360, p)], p)
    np.testing.assert_allclose(fast, full, atol=1e-5)


def test_template_and_strip_geometry_match_the_paper_and_the_rows_option() -> None:
    g = strip_geometry(360, ImageParams())
    assert g.template_cols.shape == (180,) and g.fft_len == 256 and g.search_px == 38
    bearings = (g.template_cols + 0.5) - 180.0
    assert bearings[0] == -89.5 and bearings[-1] == 89.5
    # Gaussian weight: 1 at 0 deg, ~0 at +/-90 deg
    assert g.weight.max() == pytest.approx(1.0, abs=2e-3)
    assert g.weight[0] < 0.02 and g.weight[-1] < 0.02
    tpl = reference_template(np.ones((70, 360), np.float32), ImageParams())
    assert tpl.shape == (70, 180)  # the paper's full height, the default
    fifty = ImageParams(template_rows=50)
    tpl = reference_template(np.ones((70, 360), np.float32), fifty)
    strip = measurement_strip(np.ones((70, 360), np.float32), fifty)
    assert tpl.shape == (50, 180) and strip.shape == (50, 256)  # above -30 deg (ours)
    for bad in (-1, 1, True, 2.5):
        with pytest.raises(ValueError, match="template_rows"):
            ImageParams(template_rows=bad)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="orientation_rows"):
            ImageParams(orientation_rows=bad)  # type: ignore[arg-type]


def _camera(**kw: object) -> CameraModel:
    return CameraModel(
        center_px=(320.0, 240.0), radius_px=(50.0, 200.0), **kw  # type: ignore[arg-type]
    )


def test_unwarp_follows_the_bearing_and_elevation_conventions() -> None:
    cam = _camera()
    raw = np.zeros((480, 640), np.uint8)
    # a bright spot straight ahead (raw angle 90 deg = up as displayed) at radius 125
    cv2.circle(raw, (320, 240 - 125), 4, 255, -1)
    # a spot 90 deg to the right (bearing +90 = clockwise as displayed -> raw angle 0 = +x)
    cv2.circle(raw, (320 + 125, 240), 4, 128, -1)
    pano = unwarp(raw, build_unwarp_map(cam, raw.shape))
    assert pano.shape == (70, 360)
    r, c = np.unravel_index(int(np.argmax(pano == pano.max())), pano.shape)
    bearing = (c + 0.5) - 180.0
    assert abs(bearing) <= 2.0
    # radius 125 is halfway from 50 (-50 deg) to 200 (+20 deg): elevation -15 deg
    elevation = 20.0 - (r + 0.5)
    assert abs(elevation - (-15.0)) <= 3.0
    col_right = np.argwhere((pano > 60) & (pano < 200))[:, 1]
    assert abs(np.median(col_right) + 0.5 - 180.0 - 90.0) <= 2.0


def test_unwarp_counter_clockwise_bearing_mirrors_the_panorama() -> None:
    rng = np.random.default_rng(1)
    raw = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    cw = unwarp(raw, build_unwarp_map(_camera(bearing_clockwise=True), raw.shape))
    ccw = unwarp(raw, build_unwarp_map(_camera(bearing_clockwise=False), raw.shape))
    # bearing b clockwise == bearing -b counter-clockwise: columns c <-> W - 1 - c
    diff = np.abs(cw.astype(int) - ccw[:, ::-1].astype(int))
    assert diff.max() <= 1 and diff.mean() < 0.05


def test_bgr_unwarp_equals_grey_unwarp_within_rounding() -> None:
    rng = np.random.default_rng(2)
    raw = cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (0, 0), 2)
    m = build_unwarp_map(_camera(), raw.shape)
    grey_first = unwarp(cv2.cvtColor(raw, cv2.COLOR_BGR2GRAY), m)
    colour_first = unwarp(raw, m)
    assert np.abs(grey_first.astype(int) - colour_first.astype(int)).max() <= 2


def test_unwarp_rejects_a_frame_of_the_wrong_size() -> None:
    m = build_unwarp_map(_camera(), (480, 640))
    with pytest.raises(ValueError, match="unwarp map was built for 640x480"):
        unwarp(np.zeros((240, 320), np.uint8), m)
    with pytest.raises(TypeError, match="uint8"):
        unwarp(np.zeros((480, 640), np.float32), m)


def test_preprocess_accepts_raw_frames_and_panoramas() -> None:
    rng = np.random.default_rng(4)
    raw = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    m = build_unwarp_map(_camera(), raw.shape)
    a = preprocess(raw, ImageParams(), m)
    b = preprocess(unwarp(raw, m), ImageParams())
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="neither a panorama nor a raw frame"):
        preprocess(raw, ImageParams())


def test_camera_file_round_trip_and_errors(tmp_path: Path) -> None:
    cam = _camera(forward_deg=45.0)
    again = CameraModel.from_dict(cam.to_dict())
    assert again == cam
    text = (
        "[mirror]\ncenter_px = [322.0, 242.0]\nradius_px = [62.0, 210.0]\n"
        "elevation_deg = [-50.0, 20.0]\nforward_deg = 90.0\nbearing_clockwise = true\n"
        "[unwarp]\nwidth_px = 360\nheight_px = 70\n"
    )
    path = tmp_path / "cam.toml"
    path.write_text(text)
    model = read_camera_model(path)
    assert model.center_px == (322.0, 242.0) and model.width_px == 360
    with pytest.raises(ValueError, match="unknown camera-file key"):
        CameraModel.from_dict({"mirror": {**cam.to_dict()["mirror"], "centre_px": [1, 2]}})
    with pytest.raises(ValueError, match="pair of numbers"):
        CameraModel.from_dict({"mirror": {"center_px": [1.0], "radius_px": [1.0, 2.0]}})
    with pytest.raises(ValueError, match="needs a \\[mirror\\] table"):
        CameraModel.from_dict({})
    assert math.isclose(float(model.bearings_deg()[0]), -179.5)


@settings(max_examples=40, deadline=None)
@given(
    h=st.integers(20, 75),
    cut=st.integers(0, 30),
    patch=st.sampled_from([3, 9, 17]),
    wrap=st.booleans(),
    seed=st.integers(0, 2**31),
)
def test_normalising_the_top_rows_alone_gives_the_same_bits_above_half_a_patch(
    h: int, cut: int, patch: int, wrap: bool, seed: int
) -> None:
    """The navigator normalises a frame only down to the rows its templates keep plus half
    a patch (`Navigator._frame_rows`): those rows are bit for bit the whole panorama's."""
    rng = np.random.default_rng(seed)
    pano = rng.integers(0, 256, (h, 120)).astype(np.uint8)
    stop = max(patch // 2 + 1, h - cut)
    keep = stop - patch // 2
    params = ImageParams(patch_px=patch)
    whole = normalise_patches(pano, params, wrap=wrap)[:keep]
    top = normalise_patches(pano[:stop], params, wrap=wrap)[:keep]
    assert np.array_equal(whole.view(np.uint32), top.view(np.uint32))


def test_a_map_of_the_top_rows_unwarps_those_rows_of_the_whole() -> None:
    cam = _camera()
    raw = np.random.default_rng(5).integers(0, 256, (480, 640, 3)).astype(np.uint8)
    umap = build_unwarp_map(cam, raw.shape)
    whole = unwarp(raw, umap)
    assert np.array_equal(unwarp(raw, umap.select_rows(33)), whole[:33])
    cols = np.arange(100, 160)
    assert np.array_equal(
        unwarp(raw, umap.select_columns(cols).select_rows(20)), whole[:20, 100:160]
    )
    assert umap.select_rows(whole.shape[0]) is umap  # every row: no copy of the tables
    with pytest.raises(ValueError, match="stop"):
        umap.select_rows(0)
    with pytest.raises(ValueError, match="stop"):
        umap.select_rows(whole.shape[0] + 1)
