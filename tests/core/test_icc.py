"""Image cross-correlation (Eq. 9), peaks and parabola fits."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.icc import (
    _rfft_rows,
    correlate_spectra,
    find_peaks,
    fit_peaks,
    icc,
    icc_numpy_fft,
    icc_spatial,
    match_panoramas,
    measurement_spectrum,
    nearest_peaks,
    peak_half_window,
    template_spectrum,
)
from core.image import measurement_strip, normalise_patches, reference_template, strip_geometry
from core.params import IccParams, ImageParams
from tests.core.synthetic import FeatureWorld, blurred_texture, ghosted, texture_image

IMG = ImageParams()
ICC = IccParams()


def _texture(seed: int, shape: tuple[int, int] = (70, 360)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 256, shape).astype(np.uint8), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)


@pytest.mark.parametrize(
    "width, k",
    [(360, k) for k in (-37, -12, -1, 0, 1, 5, 29)] + [(180, -18), (180, 3), (720, -70), (720, 9)],
)
def test_rolled_panorama_gives_exactly_k_columns(width: int, k: int) -> None:
    pano = _texture(k + 100, (70, width))
    deg_per_px = 360.0 / width
    res = match_panoramas(pano, np.roll(pano, k, axis=1), IMG, ICC)
    g = strip_geometry(width, IMG)
    # the integer peak sits exactly at lag k; the float32 parabola refinement within 0.01 deg
    assert int(np.argmax(res.curve)) - g.search_px == k
    assert res.shift_deg == pytest.approx(k * deg_per_px, abs=1e-2)
    assert res.peak == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("orientation_rows", [50, 0])
def test_the_shift_is_read_from_the_orientation_rows(orientation_rows: int) -> None:
    """Known answer: the top 50 rows rolled by 6 columns, the rows below by 9 (ground fixed
    to the robot turning with it). With `orientation_rows = 50` the shift is the top rows'
    6 deg, as the navigator reads it; with every row it lies between, pulled by the rest."""
    pano = _texture(7)
    cur = np.concatenate([np.roll(pano[:50], 6, axis=1), np.roll(pano[50:], 9, axis=1)])
    res = match_panoramas(pano, cur, replace(IMG, orientation_rows=orientation_rows), ICC)
    if orientation_rows:
        assert res.shift_deg == pytest.approx(6.0, abs=0.05)
    else:
        assert 6.05 < res.shift_deg < 9.0
    assert res.peak == match_panoramas(pano, cur, replace(IMG, orientation_rows=0), ICC).peak


def test_the_top_rows_are_read_at_the_peak_every_row_chose() -> None:
    """Known answer: a ghost 14 deg round, stronger than the true match in the top 50 rows
    and cancelled below them. The highest peak over every row is the true 0, and the shift
    is read at the top rows' peak nearest it, not at their own highest (the ghost)."""
    texture = blurred_texture(3)
    ref, cur = texture_image(texture), ghosted(texture, 14, 50, weight=1.2)
    res = match_panoramas(ref, cur, replace(IMG, orientation_rows=50), ICC)
    assert abs(res.shift_deg) < 0.5
    g = strip_geometry(360, IMG)
    top = icc(
        reference_template(normalise_patches(ref, IMG), IMG)[None, :50],
        measurement_strip(normalise_patches(cur, IMG), IMG)[:50], g,
    )  # fmt: skip
    assert int(np.argmax(top[0])) - g.search_px == -14  # the top rows alone: the ghost


@pytest.mark.parametrize("shift_deg", [0.25, 0.5, 0.8, -1.3, 2.6, -7.45, 12.2, -30.1])
def test_sub_pixel_shifts_are_recovered_within_a_tenth_of_a_degree(shift_deg: float) -> None:
    world = FeatureWorld.random(2)
    ref = world.panorama(5.0, 0.0, 0.0)
    cur = world.panorama(5.0, 0.0, math.radians(shift_deg))  # robot turned CCW by shift
    res = match_panoramas(ref, cur, IMG, ICC)
    assert abs(res.shift_deg - shift_deg) < 0.1


def test_fft_icc_equals_the_spatial_domain_oracle() -> None:
    g = strip_geometry(360, IMG)
    templates = np.stack(
        [reference_template(normalise_patches(_texture(s), IMG), IMG) for s in range(11)]
    )
    strip = measurement_strip(normalise_patches(_texture(99), IMG), IMG)
    fast = icc(templates, strip, g, normalise=False)
    assert fast.shape == (11, 77)
    oracle = np.stack([icc_spatial(t, strip) for t in templates])
    scale = np.abs(oracle).max()
    np.testing.assert_allclose(fast, oracle, atol=2e-5 * scale)
    np.testing.assert_allclose(icc_numpy_fft(templates, strip), oracle, atol=2e-5 * scale)


def test_batched_spectra_match_one_at_a_time_and_any_strides() -> None:
    g = strip_geometry(360, IMG)
    templates = [reference_template(normalise_patches(_texture(s), IMG), IMG) for s in range(4)]
    meas = measurement_spectrum(measurement_strip(normalise_patches(_texture(7), IMG), IMG), g)
    bank = np.stack([template_spectrum(t, g) for t in templates])  # (K, F, H)
    batched = correlate_spectra(bank.transpose(1, 0, 2), meas, g)
    single = np.concatenate(
        [correlate_spectra(template_spectrum(t, g)[:, None, :], meas, g) for t in templates]
    )
    np.testing.assert_allclose(batched, single, rtol=1e-5, atol=1e-3)


def test_a_reference_scores_one_against_itself() -> None:
    pano = _texture(1)
    g = strip_geometry(360, IMG)
    norm = normalise_patches(pano, IMG)
    scores = icc(reference_template(norm, IMG)[None], measurement_strip(norm, IMG), g)
    assert scores[0, g.search_px] == pytest.approx(1.0, abs=1e-5)
    assert scores.max() == scores[0, g.search_px]


def test_peak_window_is_21_degrees() -> None:
    assert peak_half_window(ICC, 1.0) == 10  # 21 lags centred on the peak
    curve = np.zeros((1, 77), np.float32)
    curve[0, 30] = 1.0
    curve[0, 40] = 0.9  # 10 lags away: inside the window of the higher peak
    curve[0, 52] = 0.8  # 12 lags from 40, 22 from 30: a peak of its own
    mask = find_peaks(curve, 10)
    assert list(np.flatnonzero(mask[0])) == [30, 52]


def test_flat_curves_and_end_maxima_are_not_peaks() -> None:
    mask = find_peaks(np.zeros((2, 77), np.float32), 10)
    assert not mask.any()
    rising = np.arange(77, dtype=np.float32)[None, :]
    assert not find_peaks(rising, 10).any()


def test_nearest_peak_to_the_prediction_is_chosen() -> None:
    curve = np.zeros((1, 77), np.float32)
    curve[0, 20], curve[0, 60] = 1.0, 0.5
    mask = find_peaks(curve, 10)
    assert nearest_peaks(mask, np.array([55.0]))[0] == 60
    assert nearest_peaks(mask, np.array([30.0]))[0] == 20
    assert nearest_peaks(np.zeros((1, 77), bool), np.array([30.0]))[0] == -1
    assert nearest_peaks(mask, np.array([40.0]))[0] == 20  # equally near: the lower lag


@given(
    st.floats(-0.49, 0.49), st.floats(0.001, 0.05), st.floats(0.3, 1.0), st.integers(5, 70)
)
@settings(max_examples=60, deadline=None)
def test_parabola_fit_recovers_a_sampled_parabola(
    offset: float, curvature: float, height: float, centre: int
) -> None:
    g = strip_geometry(360, IMG)
    x = np.arange(77, dtype=np.float64)
    curve = (height - curvature * (x - centre - offset) ** 2)[None, :].astype(np.float32)
    fit = fit_peaks(curve, np.array([centre]), g, ICC)
    assert fit.shift_deg[0] == pytest.approx(centre + offset - 38, abs=2e-3)
    assert fit.a2[0] == pytest.approx(-curvature, rel=1e-3, abs=1e-5)
    assert fit.height[0] == pytest.approx(height, abs=1e-4)
    expected = min(ICC.beta * height / curvature, ICC.variance_cap_deg2)
    assert fit.variance_deg2[0] == pytest.approx(expected, rel=2e-3)


def test_wide_peaks_get_the_variance_cap_and_narrow_peaks_less() -> None:
    g = strip_geometry(360, IMG)
    x = np.arange(77, dtype=np.float64)
    wide = (1.0 - 1e-5 * (x - 38) ** 2)[None].astype(np.float32)
    narrow = (1.0 - 0.02 * (x - 38) ** 2)[None].astype(np.float32)
    assert fit_peaks(wide, np.array([38]), g, ICC).variance_deg2[0] == ICC.variance_cap_deg2
    assert fit_peaks(narrow, np.array([38]), g, ICC).variance_deg2[0] < 3.0
    none = fit_peaks(narrow, np.array([-1]), g, ICC)
    assert math.isnan(none.shift_deg[0]) and math.isnan(none.variance_deg2[0])


def test_match_rejects_mismatched_shapes() -> None:
    with pytest.raises(ValueError, match="shapes differ"):
        match_panoramas(_texture(0), _texture(0, (70, 180)), IMG, ICC)


def test_constant_images_give_no_peak_and_no_nan_scores() -> None:
    flat = np.full((70, 360), 90, np.uint8)
    res = match_panoramas(flat, flat, IMG, ICC)
    assert np.all(np.isfinite(res.curve))
    assert math.isnan(res.shift_deg)  # nothing to match: reported, not invented


@pytest.mark.parametrize("width", [350, 358])
def test_odd_fft_lengths_match_the_oracle(width: int) -> None:
    g = strip_geometry(width, IMG)
    assert g.fft_len % 2 == 1
    norm = normalise_patches(_texture(3, (30, width)), IMG)
    template = reference_template(norm, IMG)
    strip = measurement_strip(normalise_patches(_texture(4, (30, width)), IMG), IMG)
    fast = icc(template[None], strip, g, normalise=False)[0]
    oracle = icc_spatial(template, strip)
    np.testing.assert_allclose(fast, oracle, atol=2e-5 * np.abs(oracle).max())


@given(
    h=st.integers(1, 9), w=st.integers(2, 40), pad=st.integers(0, 9), seed=st.integers(0, 99)
)
@settings(max_examples=60, deadline=None)
def test_row_spectra_equal_numpy_rfft_for_any_length_and_padding(
    h: int, w: int, pad: int, seed: int
) -> None:
    x = np.random.default_rng(seed).standard_normal((h, w)).astype(np.float32)
    n = w + pad
    got = _rfft_rows(x, n)
    want = np.fft.rfft(x.astype(np.float64), n=n, axis=1).T
    assert got.shape == want.shape and got.dtype == np.complex64
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-5 * max(1.0, float(np.abs(want).max())))
