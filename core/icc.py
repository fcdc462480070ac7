"""Image cross-correlation in the Fourier domain (paper Eq. 9) and peak extraction.

For a template R (H x Wt, the weighted frontal 180 deg of a reference) and a measurement
strip M (H x Wm, Wm = Wt + 2 s), the ICC coefficient at lag n is

    lambda[n] = sum_i sum_j R^i[j] M^i[j + n],     n = 0 .. 2 s,

computed as Eq. 9 does: every row is Fourier transformed separately (R zero-padded to Wm),
the row spectra are multiplied (the template's conjugated, which turns the paper's
convolution into the correlation), summed over rows, and ONE inverse transform per
reference gives lambda. Template spectra are computed once per reference. The inverse
transform is evaluated only at the 2 s + 1 lags that exist, as one small matrix product
(exactly the inverse real DFT at those lags).

Lag n corresponds to shift_px = n - s and shift_deg = (n - s) * 360 / W: positive when the
current panorama is the reference rolled right (`numpy.roll(ref, k, axis=1)`, k > 0), i.e.
current heading - reference heading, CCW positive.

Scores are lambda divided by sum_ij w_j T_ij^2 of the reference (T the normalised template,
w the azimuth weight), so a reference matched against itself scores exactly 1 at zero shift
(ours; the paper uses the raw coefficients).

Peaks (Section IV-E): a lag is a peak when it holds the highest value within a window of
`peak_window_deg` centred on it (interior lags only: a maximum at the end of the search
range is not a peak). A parabola through the peak and its neighbours gives the sub-degree
position and the second-order coefficient a2 (Section IV-F).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from core.image import (
    StripGeometry,
    measurement_strip,
    normalise_patches,
    reference_template,
    strip_geometry,
)
from core.params import IccParams, ImageParams

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
C64 = NDArray[np.complex64]


def n_freqs(fft_len: int) -> int:
    """Number of real-FFT bins, N // 2 + 1."""
    return fft_len // 2 + 1


def _rfft_rows(x: F32, n: int) -> C64:
    """(F, H) complex64 real FFT of each row of x (H, <=n), zero-padded to n.

    Uses OpenCV's row DFT, which writes its packed CCS output (Re0, Re1, Im1, ...) one
    float to the right in the unpacked buffer; moving Re0 and zeroing the imaginary parts
    that CCS leaves out unpacks it in place.
    """
    h = x.shape[0]
    if x.shape[1] < n:
        x = np.asarray(
            cv2.copyMakeBorder(x, 0, 0, 0, n - x.shape[1], cv2.BORDER_CONSTANT, value=0),
            dtype=np.float32,
        )
    buf = np.empty((h, 2 * n_freqs(n)), np.float32)
    ccs = buf[:, 1 : n + 1]
    written = cv2.dft(np.ascontiguousarray(x, dtype=np.float32), dst=ccs, flags=cv2.DFT_ROWS)
    if written is not ccs and not np.shares_memory(written, buf):  # pragma: no cover
        ccs[:] = written  # an OpenCV that allocates its own output
    buf[:, 0] = buf[:, 1]
    buf[:, 1] = 0.0
    if n % 2 == 0:
        buf[:, n + 1] = 0.0
    out: C64 = np.ascontiguousarray(buf.view(np.complex64).T)
    return out


def template_spectrum(template: F32, geometry: StripGeometry) -> C64:
    """(F, H) complex64 conjugated row spectrum of a weighted template (H, Wt)."""
    if template.ndim != 2 or template.shape[1] != geometry.template_cols.shape[0]:
        raise ValueError(
            f"template must be (H, {geometry.template_cols.shape[0]}), got {template.shape}"
        )
    out: C64 = np.conj(_rfft_rows(template, geometry.fft_len))
    return out


@lru_cache(maxsize=16)
def _energy_weights(geometry: StripGeometry) -> tuple[F64, F64]:
    """(1, Wt) float64 azimuth weight w and the divisor (w, or 1 where w = 0)."""
    w = geometry.weight.astype(np.float64)[None, :]
    safe = np.where(w > 0, w, 1.0)
    return w, safe


def template_energy(template: F32, geometry: StripGeometry) -> float:
    """sum_ij w_j T_ij^2 for a weighted template R = w T (the self-match coefficient)."""
    w, safe = _energy_weights(geometry)
    t = np.divide(template, safe)  # float64
    wt2 = np.multiply(w, t)
    wt2 *= t
    return float(np.sum(wt2))


def measurement_spectrum(strip: F32, geometry: StripGeometry) -> C64:
    """(F, H) complex64 row spectrum of a measurement strip (H, Wm)."""
    if strip.ndim != 2 or strip.shape[1] != geometry.fft_len:
        raise ValueError(f"strip must be (H, {geometry.fft_len}), got {strip.shape}")
    return _rfft_rows(strip, geometry.fft_len)


@lru_cache(maxsize=16)
def _inverse_basis(fft_len: int, n_lags: int) -> F32:
    """(2 F, L) real basis: lambda[k, n] = [Re P, Im P] (k, 2F) @ basis (inverse rDFT)."""
    f = n_freqs(fft_len)
    freq = np.arange(f)[:, None]
    lag = np.arange(n_lags)[None, :]
    c = np.full((f, 1), 2.0)
    c[0] = 1.0
    if fft_len % 2 == 0:
        c[-1] = 1.0
    phase = 2.0 * np.pi * freq * lag / fft_len
    basis = np.empty((f, 2, n_lags))
    basis[:, 0, :] = c * np.cos(phase) / fft_len
    basis[:, 1, :] = -c * np.sin(phase) / fft_len
    out = np.ascontiguousarray(basis.reshape(2 * f, n_lags), dtype=np.float32)
    out.setflags(write=False)
    return out


def correlate_spectra(
    ref_spectra: C64, meas_spectrum: C64, geometry: StripGeometry
) -> F32:
    """Eq. 9 for a batch of references: raw ICC coefficients lambda (K, 2 s + 1).

    Parameters
    ----------
    ref_spectra : (F, K, H) complex64 conjugated template spectra (any strides, unit
        stride along H).
    meas_spectrum : (F, H) complex64 measurement spectrum.
    geometry : the strip geometry.
    """
    f, k, _ = ref_spectra.shape
    # multiply corresponding rows and sum over rows: one batched (K x H) @ (H x 1) per bin
    prod = np.matmul(ref_spectra, meas_spectrum[:, :, None])  # (F, K, 1)
    # (K, F) complex = (K, 2 F) floats, Re and Im of each bin side by side
    stacked = np.ascontiguousarray(prod.reshape(f, k).T).view(np.float32)
    out: F32 = stacked @ _inverse_basis(geometry.fft_len, geometry.n_lags)
    return out


def icc(
    templates: F32, strip: F32, geometry: StripGeometry, *, normalise: bool = True
) -> F32:
    """ICC scores (K, 2 s + 1) of weighted templates (K, H, Wt) against a strip (H, Wm).

    Convenience form (computes the template spectra); the navigator caches them instead.
    With `normalise` the coefficients are divided by each template's self-match energy.
    """
    if templates.ndim == 2:
        templates = templates[None]
    spectra = np.stack([template_spectrum(t, geometry) for t in templates], axis=1)
    lam = correlate_spectra(spectra, measurement_spectrum(strip, geometry), geometry)
    if normalise:
        energy = np.array([template_energy(t, geometry) for t in templates])
        lam = (lam / np.maximum(energy, 1e-12)[:, None]).astype(np.float32)
    return lam


def icc_spatial(template: F32, strip: F32) -> F64:
    """Slow oracle: lambda[n] = sum_ij R_ij M_i,j+n by direct summation (float64)."""
    t = template.astype(np.float64)
    m = strip.astype(np.float64)
    wt = t.shape[1]
    n_lags = m.shape[1] - wt + 1
    return np.array([np.sum(t * m[:, n : n + wt]) for n in range(n_lags)])


def icc_numpy_fft(templates: F32, strip: F32) -> F64:
    """Baseline: one plain 2-D numpy FFT correlation per reference (no stored spectra)."""
    wm = strip.shape[1]
    n_lags = wm - templates.shape[2] + 1
    ms = np.fft.rfft(strip, axis=1)
    out = np.empty((templates.shape[0], n_lags))
    for i, t in enumerate(templates):
        ts = np.fft.rfft(t, n=wm, axis=1)
        out[i] = np.fft.irfft((np.conj(ts) * ms).sum(axis=0), n=wm)[:n_lags]
    return out


# ----------------------------------------------------------------------------- peaks
def peak_half_window(icc_params: IccParams, deg_per_px: float) -> int:
    """Half-width (lags) of the peak window: 21 deg -> 10 lags each side at 1 px/deg."""
    return max(1, round((icc_params.peak_window_deg / deg_per_px - 1.0) / 2.0))


@lru_cache(maxsize=8)
def _dilate_kernel(half_window: int) -> NDArray[np.uint8]:
    kernel = np.ones((1, 2 * half_window + 1), np.uint8)
    kernel.setflags(write=False)
    return kernel


_NEIGHBOURS = np.array([[1, 0, 1]], np.uint8)  # a lag's two neighbours, not the lag
_NEIGHBOURS.setflags(write=False)


def find_peaks(curves: F32, half_window: int) -> NDArray[np.bool_]:
    """(K, L) mask of peaks: interior lags holding the maximum of their window."""
    c = np.asarray(curves, dtype=np.float32)
    if c.ndim != 2:
        raise ValueError(f"curves must be (K, L), got shape {c.shape}")
    # running maximum over the window (cv2.dilate: outside the curve counts as -inf)
    mx = cv2.dilate(c, _dilate_kernel(half_window)).reshape(c.shape)
    mask: NDArray[np.bool_] = c >= mx
    # not on a plateau: strictly above at least one neighbour (a flat curve has no peak),
    # i.e. above the smaller of the two (cv2.erode over them; the ends are no peaks anyway)
    mask &= c > cv2.erode(c, _NEIGHBOURS).reshape(c.shape)
    mask[:, 0] = False
    mask[:, -1] = False
    return mask


@lru_cache(maxsize=8)
def _lag_indices(n_lags: int) -> F64:
    lags = np.arange(n_lags, dtype=np.float64)
    lags.setflags(write=False)
    return lags


def nearest_peaks(mask: NDArray[np.bool_], predicted_lag: F64) -> NDArray[np.intp]:
    """(K,) lag index of the peak nearest each predicted lag (fractional), -1 if none; of
    two peaks equally near, the lower lag."""
    n_lags = mask.shape[1]
    dist = np.subtract(_lag_indices(n_lags), np.asarray(predicted_lag)[:, None])
    np.abs(dist, out=dist)
    dist[~mask] = np.inf
    idx = dist.argmin(axis=1)
    # the minimum is the value at idx (NaN where a NaN came first): none there, no peak
    out: NDArray[np.intp] = np.where(np.isfinite(dist.min(axis=1)), idx, -1).astype(np.intp)
    return out


def anchored_peaks(
    top_mask: NDArray[np.bool_], peaks: NDArray[np.intp], predicted: F64
) -> NDArray[np.intp]:
    """(K,) the peak of each `top_mask` row nearest `peaks` (lag indices chosen on other
    curves of the same references), or nearest `predicted` where `peaks` found none (-1).

    Ours (issue 17): the orientation rows' curve has weaker, more ambiguous peaks than the
    curve over every row, so the latter picks which peak is the match. There is no bound on
    how far from the anchor the chosen peak may lie (a top-rows curve without a peak near
    it still gives its nearest one), and ties go to the lower lag (`nearest_peaks`)."""
    anchor = np.where(peaks >= 0, peaks.astype(np.float64), predicted)
    return nearest_peaks(top_mask, anchor)


@dataclass(frozen=True, slots=True, eq=False)
class PeakFit:
    """Parabola fits y = a2 x^2 + a1 x + a0 through peaks and their two neighbours.

    Attributes (all (K,), NaN where no peak)
    ----------
    shift_deg : sub-degree peak position as a shift (deg).
    height : the parabola's maximum (score).
    a2 : second-order coefficient (score / deg^2, < 0 at a true maximum).
    variance_deg2 : observation variance, Eq. 15 as `beta * height / |a2|`, capped.
    """

    shift_deg: F64
    height: F64
    a2: F64
    variance_deg2: F64


def fit_peaks(
    curves: F32, index: NDArray[np.intp], geometry: StripGeometry, params: IccParams
) -> PeakFit:
    """Parabola fit at the given lag index of each curve (-1 = no peak -> NaN).

    Eq. 15 reads Var = beta * a2; the paper then says a *wide* peak gives a *large*
    variance, which holds when a2 measures the width. We use the parabola's width
    height / |a2| (deg^2: the squared half-width where the parabola reaches zero), times
    beta, capped at `variance_cap_deg2`; a flat or inverted fit gets the cap.
    """
    k, n_lags = curves.shape
    valid = (index > 0) & (index < n_lags - 1)
    i = np.clip(index, 1, n_lags - 2)
    rows = np.arange(k)
    y0 = curves[rows, i - 1].astype(np.float64)
    y1 = curves[rows, i].astype(np.float64)
    y2 = curves[rows, i + 1].astype(np.float64)
    denom = y0 - 2.0 * y1 + y2  # = 2 a2 (per lag^2)
    curved = denom < 0
    safe = np.where(curved, denom, -1.0)
    offset = np.where(curved, np.clip(0.5 * (y0 - y2) / safe, -0.5, 0.5), 0.0)
    height = y1 - 0.25 * (y0 - y2) * offset
    dpp = geometry.deg_per_px
    a2 = 0.5 * denom / (dpp * dpp)
    width2 = np.where(curved & (height > 0), height / np.where(curved, -a2, 1.0), np.inf)
    var = np.minimum(params.beta * width2, params.variance_cap_deg2)
    shift = (i + offset - geometry.search_px) * dpp
    nan = np.full(k, np.nan)
    return PeakFit(
        shift_deg=np.where(valid, shift, nan),
        height=np.where(valid, height, nan),
        a2=np.where(valid, a2, nan),
        variance_deg2=np.where(valid, var, nan),
    )


def fit_peak_at(
    curve: F32, index: int, geometry: StripGeometry, params: IccParams
) -> tuple[float, float, float, float]:
    """Scalar `fit_peaks` for one curve: (shift_deg, height, a2, variance_deg2), NaN if none.

    Same formulas as `fit_peaks`, in plain floats (cheaper for one or two references).
    """
    n_lags = curve.shape[0]
    if not 0 < index < n_lags - 1:
        return math.nan, math.nan, math.nan, math.nan
    y0, y1, y2 = float(curve[index - 1]), float(curve[index]), float(curve[index + 1])
    denom = y0 - 2.0 * y1 + y2
    offset = min(max(0.5 * (y0 - y2) / denom, -0.5), 0.5) if denom < 0 else 0.0
    height = y1 - 0.25 * (y0 - y2) * offset
    dpp = geometry.deg_per_px
    a2 = 0.5 * denom / (dpp * dpp)
    if denom < 0 and height > 0:
        var = min(params.beta * height / -a2, params.variance_cap_deg2)
    else:
        var = params.variance_cap_deg2
    return (index + offset - geometry.search_px) * dpp, height, a2, var


def nearest_peak(mask_row: NDArray[np.bool_], predicted_lag: float) -> int:
    """Lag index of the peak of one mask row nearest `predicted_lag`, -1 if none."""
    idx = np.flatnonzero(mask_row)
    if idx.shape[0] == 0:
        return -1
    return int(idx[int(np.argmin(np.abs(idx - predicted_lag)))])


# ----------------------------------------------------------------------------- match
@dataclass(frozen=True, slots=True, eq=False)
class MatchResult:
    """Orientation difference of a current panorama against a reference.

    Attributes
    ----------
    shift_deg : current heading - reference heading (deg, CCW positive), sub-degree.
    peak : score of the peak (1 = identical images).
    variance_deg2 : Eq. 15 variance of the peak (deg^2).
    curve : (L,) ICC scores; lags_deg (L,) their shifts (deg).
    """

    shift_deg: float
    peak: float
    variance_deg2: float
    curve: F32
    lags_deg: F64


def match_panoramas(
    reference: NDArray[np.uint8],
    current: NDArray[np.uint8],
    image_params: ImageParams,
    icc_params: IccParams,
) -> MatchResult:
    """Orientation difference between two full 360 deg panoramas (H, W) uint8.

    Uses the highest peak within the search range (`image_params.search_deg`) of the ICC
    over every template row; with `image_params.orientation_rows` the shift and its
    variance are fitted, as the navigator reads its orientation, at the top rows' peak
    nearest it (`peak` and `curve` stay those of every row).
    """
    if reference.shape != current.shape:
        raise ValueError(f"panorama shapes differ: {reference.shape} vs {current.shape}")
    g = strip_geometry(reference.shape[1], image_params)
    ref_norm = normalise_patches(reference, image_params)
    cur_norm = normalise_patches(current, image_params)
    template = reference_template(ref_norm, image_params)
    strip = measurement_strip(cur_norm, image_params)
    curves = icc(template[None], strip, g)
    half = peak_half_window(icc_params, g.deg_per_px)
    mask = find_peaks(curves, half)
    scores = np.where(mask, curves, -np.inf)
    best = int(np.argmax(scores[0]))
    idx = np.asarray([best if np.isfinite(scores[0, best]) else -1], dtype=np.intp)
    fit = fit_peaks(curves, idx, g, icc_params)
    if idx[0] < 0:
        return MatchResult(math.nan, math.nan, math.nan, curves[0], g.lags_deg())
    shift_deg, variance_deg2 = float(fit.shift_deg[0]), float(fit.variance_deg2[0])
    top = image_params.orientation_rows
    if 0 < top < template.shape[0]:
        top_curves = icc(template[None, :top], strip[:top], g)
        top_idx = anchored_peaks(find_peaks(top_curves, half), idx, idx.astype(np.float64))
        top_fit = fit_peaks(top_curves, top_idx, g, icc_params)
        shift_deg, variance_deg2 = float(top_fit.shift_deg[0]), float(top_fit.variance_deg2[0])
    return MatchResult(
        shift_deg=shift_deg,
        peak=float(fit.height[0]),
        variance_deg2=variance_deg2,
        curve=curves[0],
        lags_deg=g.lags_deg(),
    )
