"""Is the robot at the start of a route? A check before a run moves (not in the paper).

The paper's repeat starts where the teaching started; nothing in its method checks that.
A run started elsewhere (after teaching, the robot stands at the route's end) steers from
a belief at distance 0 that is wrong, and stops only when localisation is lost metres
later. This check compares the current panorama with the references near the start and
with references sampled along the rest of the route, with the same ICC as the navigator
(frontal template, search range, peaks normalised by each template's self-match energy):

- `start_peak`: the best ICC peak against the references within `start_window_m` of the
  start;
- `elsewhere_peak` / `elsewhere_distance_m`: the best peak against references sampled every
  `sample_spacing_m` beyond `start_window_m + exclusion_m` along the route and farther than
  `exclusion_m` from the start's taught position (so a loop's last metres, which lie at its
  start, do not count as elsewhere); references between `start_window_m` and that are in
  neither set, so a robot up to ~2 m along may still pass;
- `reversed_peak`: the best peak near the start of the panorama turned by 180 deg (what the
  robot would see facing the other way).

The robot is at the start when `start_peak >= min_peak`, the start matches better than
anywhere else by `margin`, and better than the turned panorama does (a robot facing
backwards at the start can still score well against the start: surroundings are often
alike both ways). The ICC search range (+/- `ImageParams.search_deg`) bounds the heading
it accepts.

Measured on the simulator's 50 m route taught at 12:37, over 8 lighting conditions (ICC
scores, references sampled every 1 m): at the start 0.54-0.83 (elsewhere 0.33-0.61);
0.3 m and 10 deg off it 0.35-0.42 (elsewhere 0.27-0.31, turned 0.12-0.16); facing
backwards 0.19-0.36 against 0.55-0.81 turned; 3, 10 and 25 m along and at the end the
start scores 0.08-0.40 and beats elsewhere by at most 0.01. With pedestrians, 0.3 m and
10 deg off the start under 4 other lights (48 frames): start 0.31-0.40, at least 0.062
above elsewhere; hence `margin` 0.03, halfway. Scores against unrelated places reach ~0.3
in that world, hence the relative tests. (These figures are of the full 70-row templates,
the default; with fewer `ImageParams.template_rows` they are not measured.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.icc import (
    correlate_spectra,
    find_peaks,
    measurement_spectrum,
    peak_half_window,
    template_energy,
    template_spectrum,
)
from core.image import normalised_strip, strip_geometry, strip_source_cols
from core.params import NavParams
from core.route import Route


@dataclass(frozen=True, slots=True)
class StartCheck:
    """The outcome of `check_start` (peaks are ICC scores, 1 = identical images)."""

    at_start: bool
    start_peak: float
    start_index: int
    elsewhere_peak: float
    elsewhere_distance_m: float
    reversed_peak: float
    min_peak: float

    @property
    def facing_backwards(self) -> bool:
        """The panorama turned by 180 deg matches the start better than the panorama."""
        return self.reversed_peak > self.start_peak


def reference_peaks(
    route: Route, panorama: NDArray[np.uint8], params: NavParams, indices: NDArray[np.intp]
) -> NDArray[np.float64]:
    """(K,) the highest ICC peak of `panorama` (H, W uint8, the route's panorama size)
    against each reference in `indices` over the whole search range (NaN: no peak)."""
    ip = params.image
    if panorama.shape != (route.panorama_height, route.panorama_width):
        raise ValueError(
            f"panorama of shape {panorama.shape}, the route's are "
            f"{(route.panorama_height, route.panorama_width)}"
        )
    geom = strip_geometry(route.panorama_width, ip)
    strip = normalised_strip(panorama[:, strip_source_cols(route.panorama_width, ip)], ip)
    meas = measurement_spectrum(strip, geom)
    templates = [route.template(int(i), ip) for i in indices]
    spectra = np.stack([template_spectrum(t, geom) for t in templates], axis=1)
    energy = np.array([max(template_energy(t, geom), 1e-12) for t in templates])
    curves = (correlate_spectra(spectra, meas, geom) / energy[:, None]).astype(np.float32)
    mask = find_peaks(curves, peak_half_window(params.icc, geom.deg_per_px))
    scores = np.where(mask, curves, -np.inf).max(axis=1).astype(np.float64)
    out: NDArray[np.float64] = np.where(np.isfinite(scores), scores, np.nan)
    return out


def check_start(
    route: Route,
    panorama: NDArray[np.uint8],
    params: NavParams,
    *,
    start_window_m: float = 1.0,
    exclusion_m: float = 2.0,
    sample_spacing_m: float = 1.0,
    min_peak: float = 0.25,
    margin: float = 0.03,
) -> StartCheck:
    """Whether `panorama` was taken at the start of `route` (see the module docstring).

    Distances in metres along the route; `min_peak` and `margin` are ICC scores.
    """
    d = route.distances_m
    start_idx = np.flatnonzero(d <= d[0] + start_window_m).astype(np.intp)
    away = np.hypot(*(route.poses[:, :2] - route.poses[0, :2]).T) > exclusion_m
    far = np.flatnonzero((d > d[0] + start_window_m + exclusion_m) & away)
    sampled: NDArray[np.intp] = np.zeros(0, np.intp)
    if far.size:
        marks = np.arange(d[far[0]], d[far[-1]] + 1e-9, sample_spacing_m)
        nearest = far[np.searchsorted(d[far], marks).clip(0, far.size - 1)]
        sampled = np.unique(nearest).astype(np.intp)
    peaks = reference_peaks(route, panorama, params, np.concatenate([start_idx, sampled]))
    start_peaks, far_peaks = peaks[: start_idx.size], peaks[start_idx.size :]
    turned = np.roll(panorama, panorama.shape[1] // 2, axis=1)
    reversed_peaks = reference_peaks(route, turned, params, start_idx)
    finite = np.isfinite(reversed_peaks)
    reversed_peak = float(np.max(reversed_peaks[finite])) if np.any(finite) else -1.0
    best = int(np.nanargmax(start_peaks)) if np.any(np.isfinite(start_peaks)) else 0
    start_peak = float(np.nan_to_num(start_peaks[best], nan=-1.0))
    if far_peaks.size and np.any(np.isfinite(far_peaks)):
        k = int(np.nanargmax(far_peaks))
        elsewhere_peak, elsewhere_d = float(far_peaks[k]), float(d[sampled[k]])
    else:
        elsewhere_peak, elsewhere_d = -1.0, float("nan")
    at_start = (
        start_peak >= min_peak
        and start_peak >= elsewhere_peak + margin
        and start_peak > reversed_peak
    )
    return StartCheck(
        at_start=bool(at_start),
        start_peak=start_peak,
        start_index=int(start_idx[best]),
        elsewhere_peak=elsewhere_peak,
        elsewhere_distance_m=elsewhere_d,
        reversed_peak=reversed_peak,
        min_peak=min_peak,
    )
