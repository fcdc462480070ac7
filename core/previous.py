"""The previous per-frame code path (before issue 19's speed work), kept as an oracle and a
baseline: tests check that the navigator's outputs are bit-identical to it, and `retrace
bench` times it beside the current path in the same run.

Verbatim copies of the kernels that changed (`normalise_patches`, `correlate_spectra`,
`find_peaks`, `nearest_peaks`) and `PreviousNavigator`, a `Navigator` whose per-frame
methods (`step`, `_step_zk`, `_parallax`, `_step_matsumoto`, `_curves`) are the previous
ones calling these kernels; `_top_curves` is not what the code was but an addition, the
plain form of an option added since (`image.orientation_rows`: the ZK and baseline steps
read their orientation observations from it, at its peak nearest the one over every row),
with its own template energies. Shared with
the current navigator: construction, the spectrum banks (templates are built by `core.route`
with the current `normalise_patches`, which is bit-identical), localisation, the Kalman
filter and the controller. Do not optimise this module: its job is to stay what the code
was. (Its along-route estimate goes through `core.localisation.estimate_distance_m` like the
navigator's: that is localisation, which is shared, and with `estimate="mode"` it is the
mode + pending of before, bit for bit.)
"""

from __future__ import annotations

import math
from bisect import bisect_right
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from core import localisation as loc
from core import orientation as ori
from core import parallax as par
from core.icc import _inverse_basis, fit_peak_at, measurement_spectrum, template_energy
from core.image import F32, StripGeometry, _window_counts, check_image, template_rows, unwarp
from core.matsumoto import relocalise
from core.navigator import (
    _RAD2_PER_DEG2,
    Navigator,
    NavState,
    StepOutput,
    _Localised,
    _ref_window,
    _Sighting,
)
from core.orientation import OrientationEstimate
from core.params import ImageParams
from core.types import OdometryIncrement

C64 = NDArray[np.complex64]
F64 = NDArray[np.float64]


@lru_cache(maxsize=16)
def _inv_counts(height: int, width: int, patch: int) -> NDArray[np.float32]:
    """1 / pixels inside each clipped window: (H, 1) if width == 0 (wrapped), else (H, W)."""
    rows = _window_counts(height, patch)[:, None]
    counts = rows * patch if width == 0 else rows * _window_counts(width, patch)[None, :]
    inv = (1.0 / counts).astype(np.float32)
    inv.setflags(write=False)
    return inv


def normalise_patches(
    panorama: NDArray[np.uint8], params: ImageParams, *, wrap: bool = True
) -> F32:
    """Patch normalisation, Eq. 8: (I - mu) / sigma over a patch x patch neighbourhood.

    mu and sigma (population) come from box sums of I and I^2 (both window ends
    included; float32 on I - 128, exact for 8-bit input). With `wrap` (a full 360 deg
    panorama) azimuth wraps around; otherwise, and
    always at the top and bottom rows, the neighbourhood holds only the pixels that exist.
    sigma is floored at `params.sigma_floor`, so flat regions give finite values near 0,
    never NaN or inf.

    Parameters
    ----------
    panorama : (H, W) uint8 panorama (or an azimuth strip of one, with `wrap=False`).
    params : image parameters (`patch_px`, `sigma_floor`).
    wrap : the image spans 360 deg of azimuth.

    Returns
    -------
    (H, W) float32 normalised image.
    """
    if not isinstance(panorama, np.ndarray):
        raise TypeError(f"panorama must be a numpy array, got {type(panorama).__name__}")
    if panorama.ndim != 2:
        raise ValueError(f"panorama must be 2-D (H, W), got shape {panorama.shape}")
    if panorama.dtype != np.uint8:
        raise TypeError(f"panorama must be uint8, got {panorama.dtype}")
    patch = params.patch_px
    half = patch // 2
    h, w = panorama.shape
    if w <= patch:
        raise ValueError(f"panorama width {w} must exceed the patch size {patch}")
    # centred on 128 so float32 box sums of squares stay exact (< 2^24)
    img = np.subtract(panorama, np.float32(128.0), dtype=np.float32)
    if wrap:
        src = cv2.copyMakeBorder(img, 0, 0, half, half, cv2.BORDER_WRAP)
        cols = slice(half, half + w)
        inv = _inv_counts(h, 0, patch)
    else:
        src = img
        cols = slice(0, w)
        inv = _inv_counts(h, w, patch)
    # box sums of I and I^2 (boxFilter of the squares: faster than sqrBoxFilter, and
    # exact either way, since every partial sum is an integer below 2^24)
    s1 = cv2.boxFilter(
        src, cv2.CV_32F, (patch, patch), normalize=False, borderType=cv2.BORDER_CONSTANT
    )[:, cols]
    s2 = cv2.boxFilter(
        np.multiply(src, src), cv2.CV_32F, (patch, patch), normalize=False,
        borderType=cv2.BORDER_CONSTANT,
    )[:, cols]
    mean = np.multiply(s1, inv)
    var = np.multiply(s2, inv)
    var -= mean * mean
    np.maximum(var, np.float32(params.sigma_floor**2), out=var)
    np.sqrt(var, out=var)
    out: F32 = np.subtract(img, mean, out=mean)
    out /= var
    return out


def normalised_strip(source: NDArray[np.uint8], params: ImageParams) -> F32:
    """(Ht, Wm) normalised measurement strip from its `strip_source_cols` pixels (H, Wm + 2m),
    its top `template_rows`."""
    m = params.patch_px // 2
    norm = normalise_patches(source, params, wrap=False)
    out: F32 = norm[template_rows(norm.shape[0], params), m : norm.shape[1] - m]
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
    pr = prod.reshape(f, k).view(np.float32).reshape(f, k, 2)
    stacked = np.ascontiguousarray(pr.transpose(1, 0, 2)).reshape(k, 2 * f)
    out: F32 = stacked @ _inverse_basis(geometry.fft_len, geometry.n_lags)
    return out


def find_peaks(curves: F32, half_window: int) -> NDArray[np.bool_]:
    """(K, L) mask of peaks: interior lags holding the maximum of their window."""
    c = np.asarray(curves, dtype=np.float32)
    if c.ndim != 2:
        raise ValueError(f"curves must be (K, L), got shape {c.shape}")
    # running maximum over the window (cv2.dilate: outside the curve counts as -inf)
    mx = cv2.dilate(c, np.ones((1, 2 * half_window + 1), np.uint8))
    if mx.ndim == 1:
        mx = mx.reshape(c.shape)
    mask: NDArray[np.bool_] = c >= mx
    # not on a plateau: strictly above at least one neighbour (a flat curve has no peak)
    inner = c[:, 1:-1]
    mask[:, 1:-1] &= (inner > c[:, :-2]) | (inner > c[:, 2:])
    mask[:, 0] = False
    mask[:, -1] = False
    return mask


def nearest_peaks(mask: NDArray[np.bool_], predicted_lag: F64) -> NDArray[np.intp]:
    """(K,) lag index of the peak nearest each predicted lag (fractional), -1 if none."""
    lags = np.arange(mask.shape[1], dtype=np.float64)
    dist = np.where(mask, np.abs(lags[None, :] - np.asarray(predicted_lag)[:, None]), np.inf)
    idx = np.argmin(dist, axis=1)
    found = np.isfinite(dist[np.arange(mask.shape[0]), idx])
    out: NDArray[np.intp] = np.where(found, idx, -1).astype(np.intp)
    return out


class PreviousNavigator(Navigator):
    """`Navigator` with the previous per-frame methods and kernels (see the module docstring)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        #: top-row self-match energies by reference (`_top_curves`; memoisation, so that
        #: `retrace bench` does not time their building as the previous path's)
        self._top_energies: dict[int, float] = {}

    def step(
        self, state: NavState, image: NDArray[np.uint8], odom: OdometryIncrement
    ) -> tuple[NavState, StepOutput]:
        """One navigation update.

        Parameters
        ----------
        state : the previous state.
        image : raw frame (H, W[, 3]) uint8 (needs `unwarp_map`) or (H, W) uint8 panorama of
            the route's panorama size.
        odom : odometry since the previous step.

        Raises
        ------
        ValueError / TypeError : bad image or non-finite odometry.
        """
        if not isinstance(state, NavState):
            raise TypeError(f"state must be a NavState, got {type(state).__name__}")
        if not isinstance(odom, OdometryIncrement):
            raise TypeError(f"odom must be an OdometryIncrement, got {type(odom).__name__}")
        if not odom.is_finite():
            raise ValueError(f"odometry increment is not finite: {odom}")
        arr = check_image(image, "image")
        raw = self._strip_map is not None and arr.shape[:2] == self._strip_map.raw_shape
        if not (raw or (arr.ndim == 2 and arr.shape == self._pano_shape)):
            raise ValueError(
                f"image of shape {arr.shape} is neither a {self._pano_shape} panorama nor a "
                + ("raw frame (no unwarp map given)" if self._strip_map is None
                   else f"raw frame of shape {self._strip_map.raw_shape}")
            )
        rear_meas: NDArray[np.complex64] | None = None
        if self._rear is None:
            source = (
                unwarp(image, self._strip_map) if raw and self._strip_map
                else image[:, self._src_cols]
            )
        else:  # front and rear strips cover the panorama: unwarp and normalise it once
            pano = unwarp(image, self.unwarp_map) if raw and self.unwarp_map else image
            norm = normalise_patches(pano, self.params.image)
            rear = self._rear
            rear_meas = measurement_spectrum(norm[rear.rows, rear.strip_cols], rear.geometry)
            meas = measurement_spectrum(norm[self._front_rows, self._geom.strip_cols], self._geom)
        if rear_meas is None:
            meas = measurement_spectrum(normalised_strip(source, self.params.image), self._geom)
        if self.params.method == "matsumoto":
            return self._step_matsumoto(state, meas, odom)
        return self._step_zk(state, meas, rear_meas, odom)

    # ------------------------------------------------------------------ ZK step
    def _step_zk(
        self,
        state: NavState,
        meas: NDArray[np.complex64],
        rear_meas: NDArray[np.complex64] | None,
        odom: OdometryIncrement,
    ) -> tuple[NavState, StepOutput]:
        p = self.params
        route = self.route
        length = route.length_m
        travel = odom.distance_m
        d_prev = state.distance_m

        # prediction: Markov (shift + blur once travel > spacing) and Kalman (Eq. 10-14)
        belief = loc.predict(state.belief, travel, p.localisation)
        d_pred = loc.estimate_distance_m(belief, p.localisation, length)
        dtheta_ref = self.virtual_heading(d_pred) - self.virtual_heading(d_prev)
        orient = ori.predict(
            state.orientation, odom.dtheta_rad, dtheta_ref, odom.left_m, odom.right_m,
            p.orientation,
        )

        # ICC against the references around the predicted position
        centre = bisect_right(self._ref_d_list, d_pred)
        lo, hi = _ref_window(centre, p.icc.n_references, route.n_references)
        refs = np.arange(lo, hi)
        curves = self._curves(lo, hi, meas)
        mask = find_peaks(curves, self._half_window)
        idx = nearest_peaks(mask, self._predicted_lags(orient.theta_rad, d_pred, refs))
        rows = np.arange(refs.shape[0])
        scores = np.where(idx >= 0, curves[rows, np.maximum(idx, 0)], 0.0).astype(np.float64)

        # Markov observation
        belief = loc.observe(belief, route.distances_m[lo:hi], scores, p.localisation)
        d_est = loc.estimate_distance_m(belief, p.localisation, length)
        # the virtual reference moved with the estimate: keep the heading consistent
        orient = OrientationEstimate(
            orient.theta_rad + self.virtual_heading(d_pred) - self.virtual_heading(d_est),
            orient.var_rad2,
        )

        # relative orientation from references A and B (Eq. 7)
        a, b, u = self._segment(d_est)
        if lo <= a and b < hi:
            ab_curves = curves[a - lo : b - lo + 1]
            ab_mask = mask[a - lo : b - lo + 1]
        else:  # the estimate left the compared window (rare): correlate A and B too
            ab_curves = self._curves(a, b + 1, meas)
            ab_mask = find_peaks(ab_curves, self._half_window)
        ab = np.array([a, b], np.intp)
        ab_lags = self._predicted_lags(orient.theta_rad, d_est, ab)
        ab_peaks = nearest_peaks(ab_mask, ab_lags)
        ab_curves, top_mask = self._top_curves(a, b + 1, meas, ab_curves, ab_mask)
        if top_mask is not ab_mask:  # the peak over every row chooses, the top rows fit
            ab_peaks = nearest_peaks(top_mask, np.where(ab_peaks >= 0, ab_peaks, ab_lags))
        obs = []
        for k in range(2):
            shift_deg, _h, _a2, var_deg2 = fit_peak_at(
                ab_curves[k], int(ab_peaks[k]), self._geom, p.icc
            )
            obs.append(ori.Observation(math.radians(shift_deg), var_deg2 * _RAD2_PER_DEG2))
        sharp = bool(route.sharp_turn[a] or route.sharp_turn[b])
        straight = par.straight_after(state.straight_m, sharp, travel)
        parallax = (math.nan, math.nan)
        if rear_meas is not None and par.measuring(straight, p.parallax):
            parallax = self._parallax(a, rear_meas, obs, state.parallax_rad)
        located = _Localised(
            belief, d_est, state.nearest_index, refs, curves, scores, idx, *_teaching_only(scores)
        )
        sighting = _Sighting(orient, a, b, u, obs[0], obs[1], sharp, parallax, travel, straight)
        return self._finish(state, located, sighting)

    def _parallax(
        self,
        a: int,
        rear_meas: NDArray[np.complex64],
        front: list[ori.Observation],
        previous_rad: float,
        experiences: tuple[int, int] = (0, 0),
    ) -> tuple[float, float]:
        """Front-minus-rear shifts (rad) against references A = a and B = a + 1: the rear
        peak nearest to where the front shift and the previous parallax put it (the teaching
        only: `experiences` must be (0, 0))."""
        if experiences != (0, 0):
            raise ValueError("the previous path knows the teaching only")
        rear = self._rear
        assert rear is not None
        spectra, energy = rear.banks[0].window(a, a + 2)
        curves = correlate_spectra(spectra, rear_meas, rear.geometry) / energy[:, None]
        mask = find_peaks(curves.astype(np.float32), self._half_window)
        lag_per_rad = math.degrees(1.0) / rear.geometry.deg_per_px
        front_rad = np.array([ob.theta_rad for ob in front])
        preds = (front_rad - previous_rad) * lag_per_rad + rear.geometry.search_px
        peaks = nearest_peaks(mask, np.where(np.isfinite(preds), preds, 0.0))
        out = []
        for k, ob in enumerate(front):
            if not math.isfinite(ob.theta_rad):
                out.append(math.nan)
                continue
            shift_deg = fit_peak_at(curves[k], int(peaks[k]), rear.geometry, self.params.icc)[0]
            out.append(ob.theta_rad - math.radians(shift_deg))
        return out[0], out[1]

    # ----------------------------------------------------------- Matsumoto step
    def _step_matsumoto(
        self, state: NavState, meas: NDArray[np.complex64], odom: OdometryIncrement
    ) -> tuple[NavState, StepOutput]:
        p = self.params
        route = self.route
        n = route.n_references
        j = state.nearest_index
        lo, hi = j, min(j + 2, n)
        refs = np.arange(lo, hi)
        curves = self._curves(lo, hi, meas)
        mask = find_peaks(curves, self._half_window)
        # predicted shift against each reference relative to the current one (u = 0)
        expected = state.orientation.theta_rad + self._ref_theta[j] - self._ref_theta[refs]
        lags = np.degrees(expected) / self._geom.deg_per_px + self._geom.search_px
        idx = nearest_peaks(mask, lags)
        rows = np.arange(refs.shape[0])
        scores = np.where(idx >= 0, curves[rows, np.maximum(idx, 0)], 0.0).astype(np.float64)
        new_j = relocalise(j, float(scores[0]), float(scores[-1]) if hi - lo > 1 else -1.0, n)
        d = state.distance_m + odom.distance_m
        if new_j != j:
            d = max(d, float(route.distances_m[new_j]))
        d_hi = float(route.distances_m[min(new_j + 1, n - 1)])
        d = float(min(max(d, float(route.distances_m[new_j])), d_hi))
        dtheta_ref = float(self._ref_theta[new_j] - self._ref_theta[j])
        orient = ori.predict(
            state.orientation, odom.dtheta_rad, dtheta_ref, odom.left_m, odom.right_m,
            p.orientation,
        )
        k = new_j - lo
        curve_a, mask_a = self._top_curves(
            new_j, new_j + 1, meas, curves[k : k + 1], mask[k : k + 1]
        )
        # the peak over every row chooses (idx), the top rows' peak nearest it is fitted
        anchor = np.where(idx[k : k + 1] >= 0, idx[k : k + 1], lags[k : k + 1])
        peak_a = int(nearest_peaks(mask_a, anchor)[0])
        shift_deg, _h, _a2, var_deg2 = fit_peak_at(curve_a[0], peak_a, self._geom, p.icc)
        obs_a = ori.Observation(math.radians(shift_deg), var_deg2 * _RAD2_PER_DEG2)
        belief = loc.initial_belief(route.length_m, p.localisation, d)
        b = min(new_j + 1, n - 1)
        sharp = bool(route.sharp_turn[new_j])
        located = _Localised(belief, d, new_j, refs, curves, scores, idx, *_teaching_only(scores))
        sighting = _Sighting(
            orient, new_j, b, 0.0, obs_a, ori.NO_OBSERVATION, sharp, (math.nan, math.nan),
            odom.distance_m, state.straight_m,
        )
        return self._finish(state, located, sighting)

    def _curves(
        self, lo: int, hi: int, meas: NDArray[np.complex64], experience: int = 0
    ) -> NDArray[np.float32]:
        if experience:
            raise ValueError("the previous path knows the teaching only")
        spectra, energy = self._bank.window(lo, hi)
        raw = correlate_spectra(spectra, meas, self._geom)
        out: NDArray[np.float32] = (raw / energy[:, None]).astype(np.float32)
        return out

    def _top_curves(
        self,
        lo: int,
        hi: int,
        meas: NDArray[np.complex64],
        curves: NDArray[np.float32],
        mask: NDArray[np.bool_],
    ) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
        """The orientation observations' curves and peaks of references lo..hi-1: over the
        top `image.orientation_rows` rows (issue 17), or `curves` and `mask` when every
        template row gives them."""
        n = self.params.image.orientation_rows
        if not 0 < n < meas.shape[1]:
            return curves, mask
        spectra, _energy = self._bank.window(lo, hi)
        ip = self.params.image
        for i in range(lo, hi):
            if i not in self._top_energies:
                t = self.route.template(i, ip)[:n]
                self._top_energies[i] = max(template_energy(t, self._geom), 1e-12)
        energy = np.array([self._top_energies[i] for i in range(lo, hi)])
        raw = correlate_spectra(np.ascontiguousarray(spectra[:, :, :n]), meas[:, :n], self._geom)
        top: NDArray[np.float32] = (raw / energy[:, None]).astype(np.float32)
        return top, find_peaks(top, self._half_window)

    def _predicted_lags(
        self, theta_delta_rad: float, distance_m: float, refs: NDArray[np.intp]
    ) -> NDArray[np.float64]:
        """Lag (fractional index) where each reference's peak is expected."""
        expected = theta_delta_rad + self.virtual_heading(distance_m) - self._ref_theta[refs]
        lag: NDArray[np.float64] = expected * self._lag_per_rad + self._lag_centre
        return lag


def _teaching_only(scores: F64) -> tuple[NDArray[np.intp], F64]:
    """What `_Localised` records of the experiences when there is only the teaching (issue
    18, not part of the previous path): every reference's from it, its best score."""
    return np.zeros(scores.shape[0], np.intp), np.array([scores.max() if scores.size else 0.0])
