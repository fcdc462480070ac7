"""The faster per-frame path gives bit-identical outputs to the previous one (`core.previous`).

Kernels: property tests against the previous implementations on random inputs. Navigator:
every step of a 110-frame drive (raw BGR frames through an unwarp map, and panoramas; ZK
with and without the rear parallax, Matsumoto) compared float for float with
`PreviousNavigator` on the same frames and odometry.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from core import previous
from core.camera import CameraModel, UnwarpMap, build_unwarp_map
from core.icc import correlate_spectra, find_peaks, nearest_peaks
from core.image import column_runs, normalise_patches, strip_geometry, take_columns
from core.navigator import Navigator, NavState
from core.params import ImageParams, NavParams
from core.route import Route
from core.types import OdometryIncrement
from tests.core.synthetic import FeatureWorld

N_FRAMES = 110
STEP_M = 0.09


def _bits(a: NDArray[np.generic]) -> NDArray[np.generic]:
    arr = np.ascontiguousarray(a)
    return arr.view(np.uint32 if arr.dtype.itemsize == 4 else np.uint64)


# ----------------------------------------------------------------------------- kernels
@settings(max_examples=60, deadline=None)
@given(
    h=st.integers(3, 75),
    w=st.integers(19, 400),
    patch=st.sampled_from([3, 5, 9, 17]),
    floor=st.sampled_from([0.5, 1.0, 3.0]),
    levels=st.sampled_from([2, 16, 256]),
    wrap=st.booleans(),
    seed=st.integers(0, 2**31),
)
def test_normalise_patches_is_bit_identical_to_the_previous(
    h: int, w: int, patch: int, floor: float, levels: int, wrap: bool, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    step = 256 // levels
    pano = (rng.integers(0, levels, (h, w)) * step).astype(np.uint8)
    pano[:, : w // 3] = pano[0, 0]  # a flat region: the sigma floor
    params = ImageParams(patch_px=patch, sigma_floor=floor)
    new = normalise_patches(pano, params, wrap=wrap)
    old = previous.normalise_patches(pano, params, wrap=wrap)
    assert new.shape == old.shape and new.dtype == old.dtype and new.flags.c_contiguous
    np.testing.assert_array_equal(_bits(new), _bits(old))


@settings(max_examples=40, deadline=None)
@given(
    fov=st.sampled_from([180.0, 60.0, 120.0]),
    k=st.integers(1, 12),
    seed=st.integers(0, 2**31),
)
def test_correlate_spectra_is_bit_identical_to_the_previous(fov: float, k: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = strip_geometry(360, ImageParams(template_fov_deg=fov))
    f = g.fft_len // 2 + 1
    bank = (rng.normal(size=(k + 3, f, 70)) + 1j * rng.normal(size=(k + 3, f, 70)))
    spectra = bank.astype(np.complex64)[2 : 2 + k].transpose(1, 0, 2)  # a bank window view
    meas = (rng.normal(size=(f, 70)) + 1j * rng.normal(size=(f, 70))).astype(np.complex64)
    new = correlate_spectra(spectra, meas, g)
    old = previous.correlate_spectra(spectra, meas, g)
    np.testing.assert_array_equal(_bits(new), _bits(old))


@settings(max_examples=200, deadline=None)
@given(
    k=st.integers(1, 12),
    n_lags=st.integers(3, 90),
    half=st.integers(1, 12),
    rounding=st.sampled_from([0.0, 0.5, 2.0]),
    special=st.sampled_from(["none", "nan", "inf", "flat"]),
    seed=st.integers(0, 2**31),
)
def test_peaks_are_identical_to_the_previous(
    k: int, n_lags: int, half: int, rounding: float, special: str, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    curves = rng.normal(size=(k, n_lags)).astype(np.float32)
    if rounding:  # plateaus and ties
        curves = (np.round(curves * rounding) / rounding).astype(np.float32)
    if special == "flat":
        curves[0] = 1.0
    mask = find_peaks(curves, half)
    np.testing.assert_array_equal(mask, previous.find_peaks(curves, half))
    pred = rng.uniform(-5, n_lags + 5, k)
    if rounding:
        pred = np.round(pred * rounding) / rounding  # equidistant peaks
    if special == "nan":
        pred[0] = np.nan
    elif special == "inf":
        pred[-1] = np.inf
    new = nearest_peaks(mask, pred)
    old = previous.nearest_peaks(mask, pred)
    assert new.dtype == old.dtype
    np.testing.assert_array_equal(new, old)


@given(start=st.integers(-400, 400), n=st.integers(1, 360), rows=st.integers(1, 70))
def test_take_columns_equals_the_fancy_index(start: int, n: int, rows: int) -> None:
    image = np.arange(70 * 360, dtype=np.float32).reshape(70, 360)
    cols = np.arange(start, start + n) % 360
    runs = column_runs(cols)
    assert len(runs) <= 2
    out = take_columns(image, runs, slice(0, rows))
    assert out.flags.c_contiguous
    np.testing.assert_array_equal(out, image[:rows, cols])


def test_column_runs_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="non-empty 1-D"):
        column_runs(np.array([], np.intp))


# ----------------------------------------------------------------------------- navigator
def _raw_from_panorama(pano: NDArray[np.uint8], cam: CameraModel) -> NDArray[np.uint8]:
    """A 640 x 480 BGR donut frame whose unwarp is close to `pano` (inverse of the camera
    model, bilinear), the channels made unequal so that grey conversion rounds."""
    v, u = np.mgrid[0:480, 0:640].astype(np.float64)
    dx, dy = u - cam.center_px[0], cam.center_px[1] - v
    angle = np.degrees(np.arctan2(dy, dx))
    sign = -1.0 if cam.bearing_clockwise else 1.0
    bearing = ((angle - cam.forward_deg) * sign + 180.0) % 360.0 - 180.0
    lo, hi = cam.elevation_deg
    r0, r1 = cam.radius_px
    elevation = lo + (np.hypot(dx, dy) - r0) * (hi - lo) / (r1 - r0)
    col = (bearing + 180.0) * cam.width_px / 360.0 - 0.5
    row = (hi - elevation) * cam.height_px / (hi - lo) - 0.5
    p = pano.astype(np.int32)
    bgr = np.stack([p, np.clip(p * 7 // 8 + 20, 0, 255), 255 - p], axis=2).astype(np.uint8)
    out = cv2.remap(
        bgr, col.astype(np.float32), row.astype(np.float32), cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    return np.asarray(out, np.uint8)


@pytest.fixture(scope="module")
def drive(
    world: FeatureWorld,
) -> tuple[list[NDArray[np.uint8]], list[NDArray[np.uint8]], list[OdometryIncrement], UnwarpMap]:
    """110 frames of a drive 0.25 m beside the route, weaving +-4 deg, with its odometry
    (3 % scale error, unequal wheels): panoramas, raw BGR frames and the unwarp map."""
    cam = CameraModel()
    panos, raws, odoms = [], [], []
    theta_prev = 0.0
    for i in range(N_FRAMES):
        x = i * STEP_M
        y = 0.25 + 0.1 * math.sin(i / 15.0)
        theta = math.radians(4.0) * math.sin(i / 9.0)
        pano = world.panorama(x, y, theta, rng=np.random.default_rng(i), noise=2.0)
        panos.append(pano)
        raws.append(_raw_from_panorama(pano, cam))
        moved = STEP_M * 1.03 if i else 0.0
        odoms.append(OdometryIncrement(moved, moved + 0.002 * (i % 3), theta - theta_prev))
        theta_prev = theta
    return panos, raws, odoms, build_unwarp_map(cam, raws[0].shape)


@pytest.mark.parametrize(
    ("method", "gain", "raw", "variant"),
    [
        ("zk", 2.0, True, "default"),
        ("zk", 2.0, False, "default"),
        ("zk", 0.0, True, "default"),
        ("zk", 0.0, False, "default"),
        ("zk", 2.0, True, "paper_localisation"),
        ("zk", 2.0, True, "rows50"),
        ("zk", 2.0, False, "rows50"),
        ("zk", 0.0, True, "rows50"),
        ("zk", 0.0, False, "rows50"),
        ("matsumoto", 2.0, True, "default"),
        ("matsumoto", 2.0, False, "default"),
        ("matsumoto", 2.0, True, "rows50"),
        ("zk", 2.0, True, "orientation_all_rows"),
        ("zk", 0.0, False, "orientation_all_rows"),
        ("matsumoto", 2.0, True, "orientation_all_rows"),
    ],
)
def test_every_step_is_bit_identical_to_the_previous_path(
    route: Route,
    drive: tuple[
        list[NDArray[np.uint8]], list[NDArray[np.uint8]], list[OdometryIncrement], UnwarpMap
    ],
    method: str,
    gain: float,
    raw: bool,
    variant: str,
) -> None:
    panos, raws, odoms, umap = drive
    base = NavParams()
    params = replace(base, method=method, parallax=replace(base.parallax, gain=gain))
    if variant == "paper_localisation":  # our two options off
        loc = replace(base.localisation, observe_with_pending=False, estimate="mode")
        params = replace(params, localisation=loc)
    elif variant == "orientation_all_rows":  # the paper's form: the shift from all 70 rows
        params = replace(params, image=replace(base.image, orientation_rows=0))
    elif variant == "rows50":  # 50-row templates: the navigator unwarps 58 rows, the oracle 70
        params = replace(params, image=replace(base.image, template_rows=50))
    new = Navigator(route, params, umap if raw else None)
    old = previous.PreviousNavigator(route, params, umap if raw else None)
    s_new, s_old = new.initial_state(), old.initial_state()
    frames = raws if raw else panos
    steered = parallax_seen = 0
    for i, (frame, odom) in enumerate(zip(frames, odoms, strict=True)):
        s_new, a = new.step(s_new, frame, odom)
        s_old, b = old.step(s_old, frame, odom)
        where = f"step {i}"
        assert a.command == b.command, where
        assert a.curvature_radpm == b.curvature_radpm, where
        assert (a.at_end, a.localisation_ok) == (b.at_end, b.localisation_ok), where
        da, db = a.diagnostics, b.diagnostics
        assert da.distance_m == db.distance_m, where
        assert da.theta_delta_rad == db.theta_delta_rad, where
        assert da.theta_var_rad2 == db.theta_var_rad2, where
        assert da.parallax_rad == db.parallax_rad, where
        assert (da.ref_a, da.ref_b, da.u) == (db.ref_a, db.ref_b, db.u), where
        np.testing.assert_array_equal(_bits(da.icc_curves), _bits(db.icc_curves), where)
        np.testing.assert_array_equal(da.peak_shifts_deg, db.peak_shifts_deg, where)
        np.testing.assert_array_equal(_bits(da.belief), _bits(db.belief), where)
        assert _same_state(s_new, s_old), where
        if i % 4 == 0:  # a run prefetches between frames: memoisation only
            new.prefetch(s_new)
            old.prefetch(s_old)
        steered += a.command.omega_radps != 0.0
        parallax_seen += math.isfinite(da.parallax_a_rad)
    # the drive went along the route, and the controller steered on the way
    assert s_new.distance_m > 0.7 * (N_FRAMES - 1) * STEP_M
    assert steered > N_FRAMES // 2
    # the rear strip was measured wherever the parallax is on (ZK with a gain)
    assert (parallax_seen > N_FRAMES // 2) == (method == "zk" and gain > 0)


def _same_state(a: NavState, b: NavState) -> bool:
    """NavState equality with the belief's array compared bit for bit."""
    for name in ("orientation", "distance_m", "nearest_index", "poor_frames", "steps",
                 "parallax_rad", "straight_m", "steer_bias_radpm"):
        if getattr(a, name) != getattr(b, name):
            return False
    ba, bb = a.belief, b.belief
    return (ba.offset, ba.pending_m) == (bb.offset, bb.pending_m) and bool(
        np.array_equal(_bits(ba.p), _bits(bb.p))
    )


@pytest.mark.parametrize("method", ["zk", "matsumoto"])
def test_the_anchored_orientation_peak_is_the_previous_paths_where_it_matters(
    method: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The drive above never has the orientation rows' peak nearest the prediction differ
    from the one nearest the peak over every row. Here it does: frames with a ghost 8-20
    deg round in their top 50 rows, from predictions of theta_delta across +-25 deg, three
    steps each. Every output is bit-identical to the oracle's, and the anchored peak was not
    the nearest one in some of the steps (so the comparison tests the rule)."""
    from core import navigator as nav_module
    from tests.core.synthetic import blurred_texture, ghosted, texture_image

    differed = []
    anchored = nav_module.anchored_peaks

    def spy(top_mask: NDArray[np.bool_], peaks: NDArray[np.intp], predicted: NDArray[np.float64]
            ) -> NDArray[np.intp]:
        out = anchored(top_mask, peaks, predicted)
        differed.append(bool(np.any(out != nearest_peaks(top_mask, predicted))))
        return out

    monkeypatch.setattr(nav_module, "anchored_peaks", spy)
    texture = blurred_texture(3)
    params = replace(NavParams(), method=method)
    d = np.arange(20) * 0.35
    route = Route.from_panoramas(np.stack([texture_image(texture)] * d.size), d, params)
    new, old = Navigator(route, params), previous.PreviousNavigator(route, params)
    for ghost in (8, 14, 20, -14):
        frame = ghosted(texture, ghost, 50)
        for theta_deg in range(-25, 26, 5):
            s_new = new.initial_state(float(d[8]), theta_delta_rad=math.radians(theta_deg))
            s_old = old.initial_state(float(d[8]), theta_delta_rad=math.radians(theta_deg))
            for k in range(3):
                s_new, a = new.step(s_new, frame, OdometryIncrement(0.05, 0.05, 0.0))
                s_old, b = old.step(s_old, frame, OdometryIncrement(0.05, 0.05, 0.0))
                where = f"ghost {ghost}, theta {theta_deg}, step {k}"
                assert a.command == b.command, where
                assert a.diagnostics.theta_a_rad == b.diagnostics.theta_a_rad, where
                assert a.diagnostics.theta_delta_rad == b.diagnostics.theta_delta_rad, where
                assert _same_state(s_new, s_old), where
    assert sum(differed) >= 10, f"the anchor changed {sum(differed)} of {len(differed)} steps"
