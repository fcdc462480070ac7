"""Where on this route is the robot? Global localisation of one panorama (not in the paper).

The paper's repeat starts where teaching started, with all belief on the first state, and
says nothing of finding the robot elsewhere on the route. This module finds, without a
prior, the distance along the route, the direction the robot faces (along the route or
against it) and its heading relative to the route, from one current panorama and the
route's references, with the navigator's own image cross-correlation (ICC):

Only the top rows count (`LocaliseParams.rows_fraction`: the ground repeats).

1. **Coarse**: every k-th reference (about `coarse_spacing_m` apart) against the current
   panorama over *all* shifts (a circular row-wise FFT correlation of the frontal template
   with the whole 360 deg panorama), on images halved in both directions (2 x 2 means of
   the patch-normalised pixels: 4 times fewer products and a quarter of the storage). A
   robot facing backwards sees the reference rolled by 180 deg, so one all-shift curve
   holds both directions. The spectra of the coarse references are built once per route
   (`RouteIndex`, reused for every query on that route), chunk by chunk from the route's
   reference source, and kept within a memory budget; a longer route's are streamed on
   every query.
2. **Fine**: for the best `n_candidates` places (at least `separation_m` apart, taught
   positions included so that a loop's end is not "another place" than its start), every
   reference within `fine_window_m` against the panorama turned by the coarse shift, with
   the navigator's ICC (full resolution, frontal template, +/- `ImageParams.search_deg`,
   peaks normalised by each template's self-match, parabola fit); the best reference and
   a parabola through its neighbours' peak heights give the distance, its peak the
   heading.
3. **Confidence**: the best peak (`peak`, 1 = identical images) and its margin over the
   best peak of another candidate place at least `separation_m` away (`second_peak`,
   `second_distance_m`). The robot is on the route when `peak >= min_peak` and the
   margin is at least `min_margin`: in the simulator's campus unrelated places score up
   to ~0.3 (`core.start_check`), so the relative test carries most of the weight.

Heading (`heading_deg`): current heading minus the route's taught heading at that distance
(the virtual reference heading of Eq. 6-7, CCW positive, the sign of `shift_deg`), for
"forward"; for "reverse" minus the taught heading + 180 deg, i.e. relative to the direction
of travel found. Both wrapped to (-180, 180].

Lateral offset: the frontal template cannot tell it from a heading error (paper Fig. 3), so
the fine step also measures, at the reference it found, the front-minus-rear shift
(`parallax_deg`, the rear template of `core.parallax` on the panorama's rear half), which
`core.lateral_check` judges: a robot metres beside the path matches the place but not
the path.

Fusing several frames taken at several places (for a single ambiguous frame) is left out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from core.icc import (
    correlate_spectra,
    find_peaks,
    fit_peak_at,
    measurement_spectrum,
    n_freqs,
    peak_half_window,
    template_energy,
    template_spectrum,
)
from core.image import (
    normalise_patches,
    normalised_strip,
    strip_geometry,
    strip_source_cols,
    template_rows,
)
from core.parallax import rear_offset, rear_rows
from core.params import ImageParams, NavParams
from core.route import Route

Direction = Literal["forward", "reverse"]
F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
C64 = NDArray[np.complex64]


@dataclass(frozen=True, slots=True)
class LocaliseParams:
    """Tuning of `localise` (distances in m, peaks are ICC scores; all ours).

    Defaults: coarse references ~1 m apart; the fine window +/- 1.5 m covers the coarse
    spacing twice; another place is >= 3 m away. `min_peak` 0.40 and `min_margin` 0.05,
    measured on the simulator's "short" route (references rendered every 0.35 m at 12:37,
    top rows): on the route, under 12:37 and 09:38 light, 0 / 0.3 m off and 0 / 10 deg
    turned, peaks 0.52-1.00 with margins 0.07-0.44 (three harder cases 0.35-0.40); 6-15 m
    off the route, peaks 0.33-0.36.
    `rows_fraction`: only the top rows of the panorama count (0.5: elevations above -15 deg
    with the default camera, -50..+20 deg). The ground below changes fastest with position
    and repeats (paving, lawn): on the simulator's "short" route a frame 0.1 m from the
    start matched a place 5 m on better than the start with all rows (0.59 against 0.46
    under the 09:38 light), but the start by 0.18 with the top half (0.82 against 0.64).
    `index_budget_mb`: memory a `RouteIndex` may keep for coarse spectra (MB; ours, issue
    19): 16 MB holds a 1.3 km route's; a longer route's are built again on every query.
    """

    coarse_spacing_m: float = 1.0
    fine_window_m: float = 1.5
    n_candidates: int = 3
    separation_m: float = 3.0
    min_peak: float = 0.40
    min_margin: float = 0.05
    rows_fraction: float = 0.5
    index_budget_mb: float = 16.0

    def __post_init__(self) -> None:
        budget = self.index_budget_mb
        if not (math.isfinite(budget) and budget >= 0):
            raise ValueError(f"index_budget_mb must be finite and >= 0, got {budget!r}")
        for name in ("coarse_spacing_m", "fine_window_m", "separation_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not 0 < self.rows_fraction <= 1:
            raise ValueError(f"rows_fraction must be in (0, 1], got {self.rows_fraction!r}")
        if not (isinstance(self.n_candidates, int) and self.n_candidates >= 1):
            raise ValueError(f"n_candidates must be an integer >= 1, got {self.n_candidates!r}")


@dataclass(frozen=True, slots=True)
class Localisation:
    """Where `localise` found the robot.

    Attributes
    ----------
    on_route : the best place is clear enough (`peak` >= min_peak, margin >= min_margin).
    distance_m : along-route distance (m, on `Route.distances_m` / `profile_distance_m`).
    direction : "forward" (facing along the route) or "reverse" (facing back along it).
    heading_deg : heading relative to the direction of travel found (deg, CCW positive;
        see the module docstring).
    peak : the best ICC peak (score, 1 = identical images); `index` its reference.
    second_peak : the best peak at another candidate place (-1 when there is none);
        `second_distance_m` its distance (NaN when none).
    margin : peak - second_peak.
    coarse_peak : the best coarse (half-resolution, all-shift) score.
    shift_deg : the panorama's frontal ICC shift against reference `index` (deg, the sign
        of `shift_deg` everywhere: turning the panorama back by it aligns the two).
    parallax_deg : front-minus-rear shift against reference `index` (deg; > 0 left of the
        path facing along the route, `core.lateral_check`; NaN without rear strips).
    spread_m : 0 for one place; for a start on a stretch the frame cannot pin down
        (`core.start_stretch`), half the stretch's length (m) around `distance_m`.
    """

    on_route: bool
    distance_m: float
    direction: Direction
    heading_deg: float
    peak: float
    index: int
    second_peak: float
    second_distance_m: float
    margin: float
    coarse_peak: float
    shift_deg: float
    parallax_deg: float
    spread_m: float = 0.0


def wrap_deg(angle_deg: float) -> float:
    """Angle wrapped to (-180, 180] deg."""
    a = math.fmod(angle_deg + 180.0, 360.0)
    if a <= 0.0:
        a += 360.0
    return a - 180.0


def _halve(image: F32) -> F32:
    """(H // 2, W // 2) means of 2 x 2 blocks (odd last row / column dropped)."""
    h, w = image.shape[0] // 2 * 2, image.shape[1] // 2 * 2
    x = image[:h, :w]
    out: F32 = (0.25 * (x[0::2, 0::2] + x[1::2, 0::2] + x[0::2, 1::2] + x[1::2, 1::2])).astype(
        np.float32
    )
    return out


#: Coarse references per chunk of a `RouteIndex`: the unit it builds, keeps or streams.
INDEX_CHUNK = 256


class RouteIndex:
    """The coarse references of a route with their circular half-resolution spectra.

    Build once per route and reuse for every `localise` on it. The coarse references are
    handled in chunks of `INDEX_CHUNK`, read from the route's reference source one chunk
    at a time (never the whole route at once). The index keeps every chunk's spectra when
    they all fit in `LocaliseParams.index_budget_mb`, else none: then every query builds
    them again chunk by chunk (cost ~0.1 ms per coarse reference, plus reading its strip),
    so memory stays bounded whatever the route's length. Memory per coarse reference:
    (W/4 + 1) x H/4 complex64 (~12 KB for 360 x 70 panoramas: ~12 MB per km at 1 m).
    Results do not depend on whether it keeps them.

    Parameters
    ----------
    route : the route.
    params : navigation parameters (image parameters as the route was built with).
    settings : `LocaliseParams` (`coarse_spacing_m` between coarse references, m).
    chunk : coarse references per chunk.
    """

    def __init__(
        self,
        route: Route,
        params: NavParams,
        settings: LocaliseParams | None = None,
        *,
        chunk: int = INDEX_CHUNK,
    ) -> None:
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        self.settings = settings if settings is not None else LocaliseParams()
        spacing_m = self.settings.coarse_spacing_m
        self.route = route
        self.params = params
        self.rows = top_rows(route.panorama_height, self.settings, params.image)
        geom = strip_geometry(route.panorama_width, params.image)
        d = route.distances_m
        marks = np.arange(0.0, route.length_m + 1e-9, spacing_m)
        idx = np.unique(np.searchsorted(d, marks).clip(0, d.shape[0] - 1))
        self.indices: NDArray[np.intp] = np.unique(np.concatenate([idx, [d.shape[0] - 1]])).astype(
            np.intp
        )
        self.width = route.panorama_width // 2  # circular FFT length (half resolution)
        w = geom.weight.astype(np.float32)
        self._safe = np.where(w > 0, w, 1.0).astype(np.float32)
        self._first_col = int(geom.template_cols[0]) // 2
        k = self.indices.shape[0]
        self._bounds = [(a, min(a + chunk, k)) for a in range(0, k, chunk)]
        per_ref = (self.width // 2 + 1) * (self.rows.stop // 2) * 8 + 8  # complex64 + energy
        self._kept: list[tuple[C64, F64]] = []
        if k * per_ref <= self.settings.index_budget_mb * 1e6:
            self._kept = [self._chunk(a, b) for a, b in self._bounds]

    @property
    def nbytes(self) -> int:
        """Bytes of the kept spectra and energies (and the coarse indices)."""
        kept = sum(s.nbytes + e.nbytes for s, e in self._kept)
        return int(kept + self.indices.nbytes)

    @property
    def streamed(self) -> bool:
        """The spectra are built again, chunk by chunk, on every query (over budget)."""
        return not self._kept

    def _chunk(self, a: int, b: int) -> tuple[C64, F64]:
        """(F, b - a, H/2) conjugated spectra and (b - a,) self-match energies of coarse
        references a..b-1 (positions into `indices`), read in one pass."""
        templates = self.route.templates_at(self.indices[a:b], self.params.image)
        spectra = []
        energy = []
        for template in templates:
            weighted = template[self.rows]  # (H', Wt) = w * T
            r = _halve(weighted)
            t = _halve(weighted / self._safe[None, :])
            padded = np.zeros((r.shape[0], self.width), np.float32)
            padded[:, : r.shape[1]] = r
            spectra.append(np.conj(np.fft.rfft(padded, axis=1)).T.astype(np.complex64))
            energy.append(max(float(np.sum(r * t)), 1e-12))
        return (
            np.ascontiguousarray(np.stack(spectra, axis=1)),
            np.asarray(energy, dtype=np.float64),
        )

    def coarse_scores(self, panorama: NDArray[np.uint8]) -> F32:
        """(K, W/2) normalised ICC of every coarse reference at every shift (lag n = shift
        of n * 2 deg-per-px, circular: n > W/4 are negative shifts)."""
        return np.concatenate(list(self._chunk_scores(panorama)))

    def coarse_best(self, panorama: NDArray[np.uint8]) -> tuple[NDArray[np.intp], F64]:
        """(K,) lag and (K,) score of each coarse reference's best shift (`coarse_scores`'
        row maxima, without holding all of them)."""
        lags, scores = [], []
        for chunk in self._chunk_scores(panorama):
            lag = np.argmax(chunk, axis=1)
            lags.append(lag)
            scores.append(chunk[np.arange(chunk.shape[0]), lag].astype(np.float64))
        return np.concatenate(lags).astype(np.intp), np.concatenate(scores)

    def _chunk_scores(self, panorama: NDArray[np.uint8]) -> Iterator[F32]:
        """`coarse_scores` chunk by chunk: (b - a, W/2) for each chunk a..b-1."""
        norm = normalise_patches(panorama, self.params.image, wrap=True)
        half = _halve(norm[self.rows])
        meas = np.fft.rfft(half, axis=1).T.astype(np.complex64)  # (F, H/2)
        for c, (a, b) in enumerate(self._bounds):
            spectra, energy = self._kept[c] if c < len(self._kept) else self._chunk(a, b)
            f, k, _ = spectra.shape
            prod = np.matmul(spectra, meas[:, :, None]).reshape(f, k)  # (F, K)
            lam = np.fft.irfft(prod.T, n=self.width, axis=1)  # (K, W/2)
            # the template sits at half-resolution columns first_col..; roll: lag 0 = no shift
            lam = np.roll(lam, -self._first_col, axis=1)
            out: F32 = (lam / energy[:, None]).astype(np.float32)
            yield out


def localise(
    route: Route,
    panorama: NDArray[np.uint8],
    params: NavParams,
    *,
    index: RouteIndex | None = None,
    settings: LocaliseParams | None = None,
) -> Localisation:
    """Distance, direction and heading of `panorama` (H, W uint8) along `route`.

    See the module docstring. `index` (built for this route and these parameters) saves
    building the coarse spectra again.
    """
    s = settings if settings is not None else LocaliseParams()
    shape = (route.panorama_height, route.panorama_width)
    if not isinstance(panorama, np.ndarray) or panorama.shape != shape:
        got = getattr(panorama, "shape", type(panorama).__name__)
        raise ValueError(f"panorama of shape {got}, the route's are {shape}")
    if panorama.dtype != np.uint8:
        raise ValueError(f"panorama must be uint8, got {panorama.dtype}")
    if index is None or index.route is not route or index.settings != s:
        index = RouteIndex(route, params, s)
    best_lag, best_score = index.coarse_best(panorama)
    candidates = _candidates(route, index.indices, best_score, s)
    w = route.panorama_width
    results = []
    for c in candidates:
        lag = int(best_lag[c])
        shift_px = (2 * lag + w // 2) % w - w // 2  # half-resolution lag -> full px, signed
        results.append(_fine(route, panorama, params, int(index.indices[c]), shift_px, s))
    results.sort(key=lambda r: -r.peak)
    best = results[0]
    if abs(_relative_deg(route, best)) > 90.0:
        # Where a route comes back along itself, the robot sees the same place facing
        # forward on one leg and backward on the other: the forward reading wins a near tie.
        forward = [
            r for r in results[1:]
            if _twins(route, r.index, best.index, s.separation_m)
            and abs(_relative_deg(route, r)) <= 90
        ]  # fmt: skip
        if forward and forward[0].peak >= best.peak - s.min_margin:
            best = forward[0]
    ref = best.index
    others = [
        r for r in results
        if _apart(route, r.index, ref, s.separation_m)
        and not _twins(route, r.index, ref, s.separation_m)
    ]  # fmt: skip
    second_peak, second_d = (others[0].peak, others[0].distance_m) if others else (-1.0, math.nan)
    relative = _relative_deg(route, best)
    direction: Direction = "forward" if abs(relative) <= 90.0 else "reverse"
    heading = relative if direction == "forward" else wrap_deg(relative - 180.0)
    margin = best.peak - second_peak
    return Localisation(
        on_route=bool(best.peak >= s.min_peak and margin >= s.min_margin),
        distance_m=best.distance_m,
        direction=direction,
        heading_deg=heading,
        peak=best.peak,
        index=ref,
        second_peak=second_peak,
        second_distance_m=second_d,
        margin=margin,
        coarse_peak=float(np.max(best_score)),
        shift_deg=best.shift_deg,
        parallax_deg=best.parallax_deg,
    )


def top_rows(height: int, s: LocaliseParams, image: ImageParams) -> slice:
    """The top rows that count (an even number, at least 2), within those the frontal
    templates keep (`ImageParams.template_rows`)."""
    n = max(2, round(height * s.rows_fraction) // 2 * 2)
    return slice(0, min(n, max(2, template_rows(height, image).stop // 2 * 2)))


def _relative_deg(route: Route, result: _Fine) -> float:
    """The robot's heading relative to the route's direction at the found distance (deg,
    counter-clockwise positive) for one fine result."""
    dist, ref, shift_deg = result.distance_m, result.index, result.shift_deg
    virtual = math.degrees(float(np.interp(dist, route.distances_m, route.poses[:, 2])))
    return wrap_deg(shift_deg + math.degrees(float(route.poses[ref, 2])) - virtual)


def _twins(route: Route, i: int, j: int, separation_m: float) -> bool:
    """References i and j are one place passed twice in opposite directions: far apart
    along the route, close where they were taught, taught facing more than 90° apart."""
    d = route.distances_m
    along = abs(float(d[i] - d[j])) >= separation_m
    close = math.hypot(*(route.poses[i, :2] - route.poses[j, :2])) < separation_m
    turned = abs(wrap_deg(math.degrees(float(route.poses[i, 2] - route.poses[j, 2])))) > 90.0
    return along and close and turned


def _apart(route: Route, i: int, j: int, separation_m: float) -> bool:
    """References i and j are worth localising at separately: far apart along the route,
    and either far apart where they were taught or one place passed the other way
    (`_twins`; a loop's end and start are the same place, passed the same way)."""
    d = route.distances_m
    along = abs(float(d[i] - d[j])) >= separation_m
    taught = math.hypot(*(route.poses[i, :2] - route.poses[j, :2])) >= separation_m
    return along and (taught or _twins(route, i, j, separation_m))


def _candidates(
    route: Route, indices: NDArray[np.intp], scores: F64, s: LocaliseParams
) -> list[int]:
    """Positions (into `indices`) of the best coarse places, pairwise `_apart`."""
    order = np.argsort(-scores, kind="stable")
    chosen: list[int] = []
    for c in order:
        ref = int(indices[c])
        if all(_apart(route, ref, int(indices[o]), s.separation_m) for o in chosen):
            chosen.append(int(c))
            if len(chosen) == s.n_candidates:
                break
    return chosen


@dataclass(frozen=True, slots=True)
class _Fine:
    """The best reference near one candidate place (`_fine`)."""

    distance_m: float
    peak: float
    index: int
    shift_deg: float  # the frontal shift (deg)
    parallax_deg: float  # front minus rear shift (deg; NaN: no rear strips or no peak)


def peak_heights(
    turned: NDArray[np.uint8],
    template: Callable[[int], F32],
    refs: NDArray[np.intp],
    image: ImageParams,
    params: NavParams,
    rows: slice,
    offset_px: int = 0,
) -> tuple[F32, NDArray[np.intp], F64]:
    """ICC curves (K, L) of `turned` against `template(i)` for each of `refs` on `rows`
    (the strip turned by `offset_px` columns), the lag of each curve's highest peak in the
    search range and its height (-inf when none)."""
    width = turned.shape[1]
    geom = strip_geometry(width, image)
    strip = normalised_strip(turned[:, strip_source_cols(width, image, offset_px)], image)
    meas = measurement_spectrum(np.ascontiguousarray(strip[rows]), geom)
    spectra = np.empty((n_freqs(geom.fft_len), refs.shape[0], rows.stop), np.complex64)
    energy = np.empty(refs.shape[0])
    for k, i in enumerate(refs):
        t = np.ascontiguousarray(template(int(i))[rows])
        spectra[:, k, :] = template_spectrum(t, geom)
        energy[k] = max(template_energy(t, geom), 1e-12)
    curves = (correlate_spectra(spectra, meas, geom) / energy[:, None]).astype(np.float32)
    mask = find_peaks(curves, peak_half_window(params.icc, geom.deg_per_px))
    masked = np.where(mask, curves, -np.inf)
    lags = np.argmax(masked, axis=1)
    return curves, lags, masked[np.arange(refs.shape[0]), lags].astype(np.float64)


def _fine(
    route: Route,
    panorama: NDArray[np.uint8],
    params: NavParams,
    centre: int,
    shift_px: int,
    s: LocaliseParams,
) -> _Fine:
    """The best reference within `fine_window_m` of reference `centre` by its frontal ICC
    peak, the panorama turned back by `shift_px` first, and the front-minus-rear shift
    against it (the rear template on the panorama's rear half, `core.parallax`)."""
    ip = params.image
    d = route.distances_m
    lo = int(np.searchsorted(d, d[centre] - s.fine_window_m, side="left"))
    hi = int(np.searchsorted(d, d[centre] + s.fine_window_m, side="right"))
    refs = np.arange(lo, max(hi, lo + 1))
    geom = strip_geometry(route.panorama_width, ip)
    turned = np.roll(panorama, -shift_px, axis=1)
    rows = top_rows(route.panorama_height, s, ip)
    curves, lags, heights = peak_heights(
        turned, lambda i: route.template(i, ip), refs, ip, params, rows
    )
    if not np.any(np.isfinite(heights)):  # no peak anywhere: the coarse guess stands
        return _Fine(float(d[centre]), -1.0, centre, shift_px * geom.deg_per_px, math.nan)
    k = int(np.argmax(heights))
    fit_shift, fit_height, _, _ = fit_peak_at(curves[k], int(lags[k]), geom, params.icc)
    return _Fine(
        distance_m=_refine_distance(d[refs], heights, k),
        peak=float(fit_height),
        index=int(refs[k]),
        shift_deg=shift_px * geom.deg_per_px + fit_shift,
        parallax_deg=fit_shift - _rear_shift_deg(route, turned, params, int(refs[k])),
    )


def _rear_shift_deg(route: Route, turned: NDArray[np.uint8], params: NavParams, ref: int) -> float:
    """The rear template's shift (deg) of `turned` against reference `ref` (its highest
    peak in the search range; NaN without rear strips or a peak)."""
    if not route.has_rear:
        return math.nan
    ip = params.image
    rear_ip = route.rear_image_params(ip)
    curves, lags, heights = peak_heights(
        turned, lambda i: route.rear_template(i, ip), np.array([ref]), rear_ip, params,
        rear_rows(route.panorama_height, params.parallax), rear_offset(route.panorama_width),
    )  # fmt: skip
    if not math.isfinite(float(heights[0])):
        return math.nan
    geom = strip_geometry(route.panorama_width, rear_ip)
    return float(fit_peak_at(curves[0], int(lags[0]), geom, params.icc)[0])


def _refine_distance(d: F64, heights: F64, k: int) -> float:
    """Distance of the parabola's vertex through the peak heights at k - 1, k, k + 1
    (unevenly spaced), clamped between the neighbours; d[k] at an end or when flat."""
    if not 0 < k < d.shape[0] - 1:
        return float(d[k])
    x0, x1, x2 = float(d[k - 1]), float(d[k]), float(d[k + 1])
    y0, y1, y2 = (float(v) for v in heights[k - 1 : k + 2])
    if not all(math.isfinite(v) for v in (y0, y1, y2)) or x2 <= x0:
        return x1
    denom = (x0 - x1) * (x0 - x2) * (x1 - x2)
    if denom == 0.0:
        return x1
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / denom
    b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / denom
    if a >= 0.0:
        return x1
    return float(min(max(-b / (2.0 * a), x0), x2))
