"""Placing an experience's frames by image (issue 18; ours, beyond the paper).

`core.experiences.pick_frames` takes, for each teaching reference, the run sample its own
localisation put nearest to it, and works out the frame's heading offset from the run's
theta_delta. Both carry the kept run's errors into every later run that matches the
experience. Measured on the `experiences` group's two kept runs (campus, seed 0, the short
route's 151 references, against the simulator's truth):

- along the route the localised pick was off by mean -1.5 / -1.7 cm, max 9.3 cm; the
  sample whose panorama matches the teaching reference best (the highest ICC peak among
  those localised within `SEARCH_M`, where it is a peak) by mean -0.0 / +0.1 cm, sd 2.0 /
  1.9 cm, max 5.6 / 4.7 cm;
- in sharp turns, where the Kalman filter takes no observations and theta_delta is dead
  reckoned, the offset from theta_delta was off by -2.5 / -2.3 deg (sd 0.75, max 3.6);
  the frame's ICC shift against the teaching reference by +0.03 / +0.05 deg (sd 0.17, max
  0.4). On the straights theta_delta's offset was as good or better (sd 0.14-0.17 deg
  against 0.25 for the ICC of the nearest frame), so it stays there.

`refine_pick` does both: the best-matching candidate per reference, and in sharp turns its
measured shift as the offset. Pure: the panoramas come in as arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.experiences import FramePick, heading_offsets
from core.icc import (
    anchored_peaks,
    correlate_spectra,
    find_peaks,
    fit_peak_at,
    measurement_spectrum,
    nearest_peaks,
    peak_half_window,
    template_energy,
    template_spectrum,
)
from core.image import normalised_strip, strip_geometry, strip_source_cols
from core.params import ImageParams, NavParams
from core.route import Route

#: Candidates of a reference: the samples localised within this distance of it (m). The
#: localised pick's largest error measured was 9.3 cm.
SEARCH_M = 0.15


@dataclass(frozen=True, slots=True)
class FrameMatch:
    """How well each candidate panorama matches one teaching reference.

    Attributes
    ----------
    scores : (K,) ICC score (all template rows) of the peak nearest the expected shift (0
        where none).
    shifts_rad : (K,) the fitted shift in the ICC over the top `image.orientation_rows`
        rows at its peak nearest the one `scores` took, as the navigator reads its
        orientation observations (rad; NaN where either curve has no peak).
    """

    scores: NDArray[np.float64]
    shifts_rad: NDArray[np.float64]


def candidates(
    route: Route, distances_m: NDArray[np.float64], radius_m: float = SEARCH_M
) -> list[NDArray[np.intp]]:
    """Per teaching reference, the indices of the samples localised within `radius_m` of
    it (m), in sample order."""
    d = np.asarray(distances_m, dtype=np.float64)
    order = np.argsort(d, kind="stable")
    ds = d[order]
    ref_d = route.distances_m
    lo = np.searchsorted(ds, ref_d - radius_m, side="left")
    hi = np.searchsorted(ds, ref_d + radius_m, side="right")
    return [np.sort(order[a:b]).astype(np.intp) for a, b in zip(lo, hi, strict=True)]


def measurement_spectra(
    panoramas: NDArray[np.uint8], width: int, image: ImageParams
) -> NDArray[np.complex64]:
    """(K, F, H) measurement spectra of panoramas (K, H, W): each one's frontal strip,
    patch-normalised, as the navigator measures a frame."""
    geom = strip_geometry(width, image)
    cols = strip_source_cols(width, image)
    return np.stack([
        measurement_spectrum(normalised_strip(p[:, cols], image), geom) for p in panoramas
    ]) if len(panoramas) else np.empty((0,), np.complex64)


def match_reference(
    route: Route,
    index: int,
    spectra: Sequence[NDArray[np.complex64]],
    expected_rad: NDArray[np.float64],
    params: NavParams,
) -> FrameMatch:
    """ICC of each candidate (its `measurement_spectra` row, (F, H)) against teaching
    reference `index`, as the navigator scores it (all template rows, the peak nearest the
    expected shift `expected_rad`, one per candidate, rad) and reads the orientation (its
    `image.orientation_rows`)."""
    ip = params.image
    geom = strip_geometry(route.panorama_width, ip)
    template = route.template(index, ip)
    spectrum = template_spectrum(template, geom)[:, None, :]  # (F, 1, H)
    energy = max(template_energy(template, geom), 1e-12)
    rows = template.shape[0]
    top = ip.orientation_rows if 0 < ip.orientation_rows < rows else rows
    top_energy = max(template_energy(template[:top], geom), 1e-12)
    half = peak_half_window(params.icc, geom.deg_per_px)
    lag_per_rad = math.degrees(1.0) / geom.deg_per_px
    scores, shifts = [], []
    for meas, expected in zip(spectra, np.asarray(expected_rad, np.float64), strict=True):
        lag = np.array([expected * lag_per_rad + geom.search_px])
        # the ICC is a sum over rows (Eq. 9): the top rows' curve and the rest make the whole
        top_raw = correlate_spectra(spectrum[:, :, :top], meas[:, :top], geom)
        raw = top_raw if top == rows else (
            top_raw + correlate_spectra(spectrum[:, :, top:], meas[:, top:], geom)
        )
        curve = (raw / energy).astype(np.float32)
        peak = int(nearest_peaks(find_peaks(curve, half), lag)[0])
        if peak < 0:
            scores.append(0.0)
            shifts.append(math.nan)
            continue
        scores.append(float(curve[0, peak]))
        if top < rows:  # as the navigator: this peak chooses, the top rows' nearest one fits
            curve = (top_raw / top_energy).astype(np.float32)
            chosen = np.array([peak], np.intp)
            peak = int(anchored_peaks(find_peaks(curve, half), chosen, lag)[0])
        shift_deg = fit_peak_at(curve[0], peak, geom, params.icc)[0] if peak >= 0 else math.nan
        shifts.append(math.radians(shift_deg))
    return FrameMatch(np.array(scores, np.float64), np.array(shifts, np.float64))


def refine_pick(
    route: Route,
    pick: FramePick,
    distances_m: NDArray[np.float64],
    theta_delta_rad: NDArray[np.float64],
    reference_candidates: list[NDArray[np.intp]],
    matches: list[FrameMatch],
) -> FramePick:
    """`pick` with each reference's frame the candidate that matches it best and, in a sharp
    turn, that frame's measured shift as its offset (see the module docstring).

    `reference_candidates[i]` are increasing sample indices (into `distances_m` /
    `theta_delta_rad`, from `candidates`)
    and `matches[i]` their `match_reference` against reference i. The samples are in the
    order they were taken (a forward run: the order along the route, which the localised
    distances being corrected need not keep). The best candidate is taken only where it is
    a peak: with candidates taken before and after it. A reference whose scores only rise
    towards an end of its candidates (the light changed the scene's look so much that the
    score no longer peaks at the place), that has fewer than 3 candidates or that matches
    nowhere keeps `pick`'s frame; a sharp-turn frame without a measured shift keeps its
    theta_delta offset. Then no reference keeps a frame taken no later than its
    predecessor's while a later candidate matches it (`_in_order`).
    """
    n = route.n_references
    if len(reference_candidates) != n or len(matches) != n:
        raise ValueError(f"need candidates and matches for each of the {n} references")
    samples = pick.samples.copy()
    for i, (cand, match) in enumerate(zip(reference_candidates, matches, strict=True)):
        if cand.shape != match.scores.shape:
            raise ValueError(f"reference {i}: {cand.shape[0]} candidates, "
                             f"{match.scores.shape[0]} scores")
        if cand.size < 3 or match.scores.max() <= 0:
            continue
        best = int(np.argmax(match.scores))
        if 0 < best < cand.size - 1:  # a peak between candidates, not a slope to an end
            samples[i] = cand[best]
    samples = _in_order(samples, reference_candidates, matches)
    d = np.asarray(distances_m, np.float64)[samples]
    offsets = heading_offsets(route, d, np.asarray(theta_delta_rad, np.float64)[samples])
    for i, (cand, match) in enumerate(zip(reference_candidates, matches, strict=True)):
        if not route.sharp_turn[i]:
            continue
        where = np.flatnonzero(cand == samples[i])
        if where.size and math.isfinite(match.shifts_rad[where[0]]):
            offsets[i] = float(match.shifts_rad[where[0]])
    return FramePick(samples, d, offsets)


def _in_order(
    samples: NDArray[np.intp],
    reference_candidates: list[NDArray[np.intp]],
    matches: list[FrameMatch],
) -> NDArray[np.intp]:
    """`samples` (one per reference, in route order) made strictly increasing where the
    candidates allow: a reference whose frame is not later than its predecessor's takes its
    best-scoring candidate taken after it (a forward run reaches the places in order).

    Two places given one frame look alike to every later run: the Matsumoto baseline, which
    advances only to a strictly better next reference, stalled on such a pair in a corner
    (issue 18, the +4 EV experience). Where no candidate comes later the frame is kept.
    """
    out = samples.copy()
    for i in range(1, out.size):
        if out[i] > out[i - 1]:
            continue
        cand, scores = reference_candidates[i], matches[i].scores
        later = cand > out[i - 1]
        if later.any() and scores[later].max() > 0:
            out[i] = cand[later][int(np.argmax(scores[later]))]
    return out
