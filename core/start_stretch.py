"""Somewhere along a stretch of the route: a start that one frame cannot pin down (ours).

`core.global_localisation` answers with one place and refuses when its frontal peak is
below `LocaliseParams.min_peak`. Where the view changes little along a few metres, the
right place can score no better than its neighbours: at the end of the 322 m route under
the 10:27 sun every reference between 319 and 324 m has a frontal peak of 0.37-0.40 (rear
0.50-0.53), so one frame taken at 324.1 m found 320.7 m with a peak of 0.396 and was
refused, although no other place came near (margin 0.067).

This module looks along the stretch instead. Around the place found it measures, for
every reference within `StretchParams.window_m`, the frontal peak and the rear peak (the
rear template of `core.parallax` on the panorama's rear half), and takes the stretch: the
extent of the references whose frontal peak lies within `peak_delta` of the best. `admit`
then starts the robot in the middle of the stretch, with a belief spread over it
(`Localisation.spread_m`) for the run's own Markov filter to resolve while driving, when

- the other places are clearly worse (the localisation's margin holds),
- the stretch is at most `max_length_m` long,
- and the frame matches the stretch: at one reference the frontal peak, or the mean of
  the frontal and rear peaks (both halves of the panorama as evidence), reaches `min_peak`.

It is asked only when the one-place answer refused for its peak: where that answer
starts a run, the run starts as before, and a robot found beside the path
(`core.lateral_check`, judged at the place found) stays refused.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from core.global_localisation import (
    Localisation,
    LocaliseParams,
    RouteIndex,
    localise,
    peak_heights,
    top_rows,
)
from core.image import strip_geometry
from core.parallax import rear_offset, rear_rows
from core.params import NavParams, require_positive
from core.route import Route

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class StretchParams:
    """Tuning of `find_stretch` and `admit` (m, ICC scores; ours).

    `window_m`: references within this distance of the place found are looked at (the
    10:27 end's flat stretch is 4.9 m long). `peak_delta`: a reference whose frontal peak
    is within this of the best is part of the stretch (the sensor noise between
    neighbouring references' peaks is ~0.01-0.02). `max_length_m`: the longest stretch a
    start may be spread over; the Markov belief window is +/- 1.75 m
    (`LocalisationParams.window_half_m`), so a longer spread is cut to it.
    """

    window_m: float = 6.0
    peak_delta: float = 0.03
    max_length_m: float = 6.0

    def __post_init__(self) -> None:
        require_positive("window_m", self.window_m)
        require_positive("peak_delta", self.peak_delta)
        require_positive("max_length_m", self.max_length_m)


@dataclass(frozen=True, slots=True, eq=False)
class Stretch:
    """The references around a found place, and the stretch among them.

    Attributes
    ----------
    distances_m : (K,) along-route distance of each reference looked at (m).
    front_peaks, rear_peaks : (K,) their frontal / rear ICC peaks (-1 when none).
    members : (K,) bool, the reference is on the stretch.
    """

    distances_m: F64
    front_peaks: F64
    rear_peaks: F64
    members: NDArray[np.bool_]

    @property
    def lo_m(self) -> float:
        """Where the stretch begins (m)."""
        return float(self.distances_m[self.members].min())

    @property
    def hi_m(self) -> float:
        """Where the stretch ends (m)."""
        return float(self.distances_m[self.members].max())

    @property
    def length_m(self) -> float:
        return self.hi_m - self.lo_m

    @property
    def centre_m(self) -> float:
        return 0.5 * (self.lo_m + self.hi_m)

    @property
    def best_peak(self) -> float:
        """The best evidence on the stretch: at one reference, the frontal peak or the mean
        of the frontal and rear peaks, whichever is higher."""
        f, r = self.front_peaks[self.members], self.rear_peaks[self.members]
        return float(np.max(np.maximum(f, np.where(r >= 0, 0.5 * (f + r), -1.0))))


def find_stretch(
    route: Route,
    panorama: NDArray[np.uint8],
    params: NavParams,
    found: Localisation,
    settings: StretchParams | None = None,
    localise_settings: LocaliseParams | None = None,
) -> Stretch:
    """The references within `window_m` of where `found` put `panorama` (H, W uint8) on
    `route`, and the stretch among them (see the module docstring)."""
    s = settings if settings is not None else StretchParams()
    ls = localise_settings if localise_settings is not None else LocaliseParams()
    ip = params.image
    d = route.distances_m
    lo = int(np.searchsorted(d, found.distance_m - s.window_m, side="left"))
    hi = int(np.searchsorted(d, found.distance_m + s.window_m, side="right"))
    refs = np.arange(lo, max(hi, lo + 1))
    geom = strip_geometry(route.panorama_width, ip)
    # the panorama turned back by the heading found: the frontal template where it matched
    shift_px = round(found.shift_deg / geom.deg_per_px)
    turned = np.roll(panorama, -shift_px, axis=1)
    rows = top_rows(route.panorama_height, ls, ip)
    front = peak_heights(turned, lambda i: route.template(i, ip), refs, ip, params, rows)[2]
    rear = np.full(refs.shape[0], -np.inf)
    if route.has_rear:
        rear = peak_heights(
            turned, lambda i: route.rear_template(i, ip), refs, route.rear_image_params(ip),
            params, rear_rows(route.panorama_height, params.parallax),
            rear_offset(route.panorama_width),
        )[2]  # fmt: skip
    front64 = np.where(np.isfinite(front), front, -1.0).astype(np.float64)
    rear64 = np.where(np.isfinite(rear), rear, -1.0).astype(np.float64)
    return Stretch(
        distances_m=d[refs].astype(np.float64),
        front_peaks=front64,
        rear_peaks=rear64,
        members=_members(front64, s.peak_delta),
    )


def _members(peaks: F64, delta: float) -> NDArray[np.bool_]:
    """The references whose peaks are within `delta` of the best (not only neighbours of
    the best: noise dips a flat stretch's peaks here and there)."""
    out: NDArray[np.bool_] = peaks >= float(np.max(peaks)) - delta
    return out


def admit(
    found: Localisation,
    stretch: Stretch,
    settings: StretchParams | None = None,
    localise_settings: LocaliseParams | None = None,
) -> Localisation | None:
    """`found` moved to the middle of `stretch`, on the route, with `spread_m` half its
    length, when the stretch admits a start (module docstring); None when it does not."""
    s = settings if settings is not None else StretchParams()
    ls = localise_settings if localise_settings is not None else LocaliseParams()
    if not (
        found.margin >= ls.min_margin
        and stretch.length_m <= s.max_length_m
        and stretch.best_peak >= ls.min_peak
    ):
        return None
    return replace(
        found, on_route=True, distance_m=stretch.centre_m, spread_m=0.5 * stretch.length_m
    )


def localise_on_stretch(
    route: Route,
    panorama: NDArray[np.uint8],
    params: NavParams,
    *,
    index: RouteIndex | None = None,
    settings: LocaliseParams | None = None,
    stretch: StretchParams | None = None,
) -> Localisation:
    """`core.global_localisation.localise`, and where it refuses, the stretch around the
    place it found when that admits a start (`find_stretch`, `admit`)."""
    found = localise(route, panorama, params, index=index, settings=settings)
    if found.on_route:
        return found
    around = find_stretch(route, panorama, params, found, stretch, settings)
    return admit(found, around, stretch, settings) or found
