"""Placing an experience's frames by image (issue 18; ours, beyond the paper).

`core.experiences.pick_frames` takes, for each teaching reference, the run sample its own
localisation put nearest to it, and works out the frame's heading offset from the run's
theta_delta. Both carry the kept run's errors into every later run that matches the
experience. Measured on the `experiences` group's two kept runs (campus, seed 0, the short
route's 151 references, against the simulator's truth):

- along the route the localised pick was off by mean -1.5 / -1.7 cm, sd 2.3-2.5 cm, max
  9.3 cm; the sample whose panorama matches the teaching reference best (the highest ICC
  peak among those localised within `SEARCH_M`) was off by mean -0.2 / 0.0 cm, sd 1.9 cm,
  max 4.3-4.7 cm;
- in sharp turns, where the Kalman filter takes no observations and theta_delta is dead
  reckoned, the offset from theta_delta was off by -2.3 to -2.5 deg (sd 0.75, max 3.6);
  the ICC shift of the frame against the teaching reference by +0.14 to +0.21 deg (sd
  0.3). On the straights theta_delta was the better (sd 0.17 deg against 0.25), so it
  stays there.

`refine_pick` does both: the best-matching candidate per reference, and in sharp turns its
measured shift as the offset. Pure: the panoramas come in as arrays.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.experiences import FramePick, heading_offsets
from core.icc import (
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
from core.params import NavParams
from core.route import Route

#: Candidates of a reference: the samples localised within this distance of it (m). The
#: localised pick's largest error measured was 9.3 cm.
SEARCH_M = 0.15


@dataclass(frozen=True, slots=True)
class FrameMatch:
    """How well each candidate panorama matches one teaching reference.

    Attributes
    ----------
    scores : (K,) ICC score of the peak nearest the expected shift (0 where none).
    shifts_rad : (K,) that peak's fitted shift over the orientation rows (rad, NaN if none).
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


def match_reference(
    route: Route,
    index: int,
    panoramas: Iterable[NDArray[np.uint8]],
    expected_rad: NDArray[np.float64],
    params: NavParams,
) -> FrameMatch:
    """ICC of each panorama (H, W) against teaching reference `index`, as the navigator
    scores it (all template rows, the peak nearest the expected shift `expected_rad`, one
    per panorama, rad) and reads the orientation (its `image.orientation_rows`)."""
    ip = params.image
    width = route.panorama_width
    geom = strip_geometry(width, ip)
    cols = strip_source_cols(width, ip)
    template = route.template(index, ip)
    spectrum = template_spectrum(template, geom)[:, None, :]  # (F, 1, H)
    energy = max(template_energy(template, geom), 1e-12)
    rows = template.shape[0]
    top = ip.orientation_rows if 0 < ip.orientation_rows < rows else rows
    top_energy = max(template_energy(template[:top], geom), 1e-12)
    half = peak_half_window(params.icc, geom.deg_per_px)
    lag_per_rad = math.degrees(1.0) / geom.deg_per_px
    scores, shifts = [], []
    for pano, expected in zip(panoramas, np.asarray(expected_rad, np.float64), strict=True):
        meas = measurement_spectrum(normalised_strip(pano[:, cols], ip), geom)
        lag = np.array([expected * lag_per_rad + geom.search_px])
        curve = (correlate_spectra(spectrum, meas, geom) / energy).astype(np.float32)
        peak = int(nearest_peaks(find_peaks(curve, half), lag)[0])
        if peak < 0:
            scores.append(0.0)
            shifts.append(math.nan)
            continue
        scores.append(float(curve[0, peak]))
        if top < rows:
            top_curve = correlate_spectra(spectrum[:, :, :top], meas[:, :top], geom) / top_energy
            curve = top_curve.astype(np.float32)
            peak = int(nearest_peaks(find_peaks(curve, half), lag)[0])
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

    `reference_candidates[i]` are sample indices (into `distances_m` / `theta_delta_rad`)
    and `matches[i]` their `match_reference` against reference i. The best candidate is
    taken only where it is a peak: with candidates on both sides of it along the route.
    A reference whose scores only rise towards an end of its candidates (the light changed
    the scene's look so much that the score no longer peaks at the place), that has fewer
    than 3 candidates or that matches nowhere keeps `pick`'s frame; a sharp-turn frame
    without a measured shift keeps its theta_delta offset.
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
        along = np.argsort(np.asarray(distances_m, np.float64)[cand], kind="stable")
        best = int(np.argmax(match.scores[along]))
        if 0 < best < cand.size - 1:  # a peak between candidates, not a slope to an end
            samples[i] = cand[along[best]]
    d = np.asarray(distances_m, np.float64)[samples]
    offsets = heading_offsets(route, d, np.asarray(theta_delta_rad, np.float64)[samples])
    for i, (cand, match) in enumerate(zip(reference_candidates, matches, strict=True)):
        if not route.sharp_turn[i]:
            continue
        where = np.flatnonzero(cand == samples[i])
        if where.size and math.isfinite(match.shifts_rad[where[0]]):
            offsets[i] = float(match.shifts_rad[where[0]])
    return FramePick(samples, d, offsets)
