"""The navigator: one pure step from (state, image, odometry) to (state, command).

    nav = Navigator(route, params, unwarp_map)      # unwarp_map only for raw frames
    state = nav.initial_state()
    state, out = nav.step(state, frame, odometry_increment)
    robot.send(add_curvature(out.command, out.curvature_radpm))  # core.steering

State in, state out: `NavState` is a frozen value; the navigator holds only the route, the
parameters and a bounded cache of reference spectra (pure memoisation), so one navigator
may serve several states. Methods: "zk" (the paper) and "matsumoto" (single nearest
reference, relocalise when the next matches better; paper Section IV-B baseline).

Experiences (issue 18, `core.experiences`): `Navigator(route, params, experiences=(...))`
matches the frame against the references of the teaching (experience 0) and of every
experience (1..E-1), each with its own spectrum bank; per place the experience whose peak
nearest the predicted orientation (its heading offset in the prediction) scores best gives
the score for the Markov observation, and at A and B its curve and offset give the
orientation observations (theta_delta = shift + offset) and its rear template the parallax.
Ties go to the lower index (the teaching first). Without experiences every number is the
one the teaching alone gives.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from core import localisation as loc
from core import orientation as ori
from core import parallax as par
from core.camera import UnwarpMap
from core.experiences import Experience
from core.icc import (
    anchored_peaks,
    correlate_spectra,
    find_peaks,
    fit_peak_at,
    measurement_spectrum,
    n_freqs,
    nearest_peaks,
    peak_half_window,
    template_energy,
    template_spectrum,
)
from core.image import (
    StripGeometry,
    check_image,
    column_runs,
    normalise_patches,
    normalised_strip,
    strip_geometry,
    strip_source_cols,
    take_columns,
    template_rows,
    unwarp,
)
from core.localisation import Belief
from core.matsumoto import relocalise
from core.orientation import OrientationEstimate
from core.params import NavParams
from core.route import Route, weighted_template
from core.steering import integrate_bias, steering_command
from core.types import STOP, OdometryIncrement, Twist


@dataclass(frozen=True, slots=True)
class NavState:
    """Everything the navigator carries from one step to the next.

    Attributes
    ----------
    belief : along-route Markov belief (local window around the mode).
    orientation : relative-orientation Kalman estimate theta_delta (rad, rad^2).
    distance_m : current along-route distance estimate (m).
    nearest_index : Matsumoto mode: index of the current nearest reference.
    poor_frames : consecutive frames of poor localisation quality.
    steps : steps taken since `initial_state`.
    parallax_rad : smoothed front-minus-rear ICC shift (rad; `core.parallax`), 0 when off.
    straight_m : distance travelled since the last sharp turn (m; inf before the first).
    steer_bias_radpm : the steering law's integral curvature bias (rad/m; `core.steering`).
    """

    belief: Belief
    orientation: OrientationEstimate
    distance_m: float
    nearest_index: int = 0
    poor_frames: int = 0
    steps: int = 0
    parallax_rad: float = 0.0
    straight_m: float = math.inf
    steer_bias_radpm: float = 0.0


@dataclass(frozen=True, slots=True, eq=False)
class StepDiagnostics:
    """What the navigator saw and decided in one step (for the live view and recordings).

    Attributes
    ----------
    belief : (K,) belief over the window states; `state_distances_m` (K,) their distances.
    ref_indices : (R,) route indices of the references compared (R <= 11).
    icc_curves : (R, L) ICC scores (normalised, 1 = identical) per reference and lag;
        `lags_deg` (L,) the shift of each lag (deg).
    peak_scores : (R,) score of the peak nearest the predicted orientation (0 if none).
    peak_shifts_deg : (R,) position of that peak, whole lags (deg, NaN if none). The
        sub-degree fits of A and B, `theta_a_rad` and `theta_b_rad`, are read from their ICC
        over the top `image.orientation_rows` rows, not from these curves, so they may sit
        a little off these peaks.
    ref_a, ref_b : route indices of the references behind / in front; u in [0, 1].
    theta_a_rad, theta_b_rad : observed theta_delta_A / _B (rad, NaN if no peak).
    var_a_rad2, var_b_rad2 : their observation variances (rad^2, NaN if no peak).
    gate_a, gate_b : the validation-gate decisions (False also when not observed).
    observed : an observation update was applied this step.
    theta_delta_rad, theta_var_rad2 : the Kalman estimate after the step.
    sharp_turn : the robot is in a sharp turn (observation updates suspended).
    distance_m : along-route estimate (m); `concentration` the belief mass near the mode.
    best_score : the highest peak score among the compared references.
    parallax_a_rad, parallax_b_rad : front-minus-rear shift against A / B this step (rad,
        NaN when not measured: parallax off, no peak, a sharp turn or just after one).
    parallax_rad : the smoothed parallax after the step (rad; 0 when off or in a turn).
    steer_theta_rad : the angle the steering law zeroed, theta_delta + gain * parallax (rad).
    steer_bias_radpm : the integral curvature bias after the step (rad/m; ZK only).
    ref_experiences : (R,) experience whose peak each compared reference used (0 = the
        teaching; `core.experiences`).
    experience_a, experience_b : the experience used at A and at B.
    experience_best : (E,) best peak score of each experience among the compared references
        (the teaching first).
    """

    belief: NDArray[np.float64]
    state_distances_m: NDArray[np.float64]
    ref_indices: NDArray[np.intp]
    icc_curves: NDArray[np.float32]
    lags_deg: NDArray[np.float64]
    peak_scores: NDArray[np.float64]
    peak_shifts_deg: NDArray[np.float64]
    ref_a: int
    ref_b: int
    u: float
    theta_a_rad: float
    theta_b_rad: float
    var_a_rad2: float
    var_b_rad2: float
    gate_a: bool
    gate_b: bool
    observed: bool
    theta_delta_rad: float
    theta_var_rad2: float
    sharp_turn: bool
    distance_m: float
    concentration: float
    best_score: float
    parallax_a_rad: float = math.nan
    parallax_b_rad: float = math.nan
    parallax_rad: float = 0.0
    steer_theta_rad: float = 0.0
    steer_bias_radpm: float = 0.0
    ref_experiences: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, np.intp))
    experience_a: int = 0
    experience_b: int = 0
    experience_best: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True, slots=True, eq=False)
class StepOutput:
    """Result of one navigator step.

    Attributes
    ----------
    command : velocity command (never NaN); STOP at the end or when localisation is lost.
        Without the curvature bias, which goes on at the speed actually sent.
    curvature_radpm : curvature to add to the sent command, omega += v * curvature (rad/m;
        the steering law's integral action, `core.steering.add_curvature`).
    progress : along-route progress, 0..1.
    at_end : the estimate has reached the end of the route.
    localisation_ok : False after `quality.lost_after_frames` consecutive poor frames (see
        `core.params.QualityParams`).
    diagnostics : see `StepDiagnostics`.
    """

    command: Twist
    progress: float
    at_end: bool
    localisation_ok: bool
    diagnostics: StepDiagnostics
    curvature_radpm: float = 0.0


class _SpectrumBank:
    """Conjugated template spectra of a run of consecutive references, built on demand.

    Holds at most `capacity` references, laid out (K, F, H) so that any window of
    consecutive references is a view. Memoisation only: results never depend on it.
    """

    def __init__(
        self,
        n_references: int,
        height: int,
        geometry: StripGeometry,
        template: Callable[[int], NDArray[np.float32]],
        capacity: int = 40,
        top_rows: int | None = None,
    ) -> None:
        self._n = n_references
        self._template = template
        self._geom = geometry
        self._capacity = min(capacity, n_references)
        f = n_freqs(self._geom.fft_len)
        self._data = np.empty((self._capacity, f, height), np.complex64)
        #: self-match energies over all rows ([0]) and over the top `top_rows` ([1])
        self._energy = np.ones((self._capacity, 2))
        self._top_rows = height if top_rows is None else min(top_rows, height)
        self._base = 0
        self._count = 0
        self.built = 0  # spectra computed so far (a cache statistic)

    @property
    def capacity(self) -> int:
        """The most references held (a window may span at most this many)."""
        return self._capacity

    def clear(self) -> None:
        self._count = 0

    def _compute(self, index: int, slot: int) -> None:
        self.built += 1
        t = self._template(index)
        self._data[slot] = template_spectrum(t, self._geom)
        self._energy[slot, 0] = max(template_energy(t, self._geom), 1e-12)
        self._energy[slot, 1] = (
            self._energy[slot, 0] if self._top_rows == t.shape[0]
            else max(template_energy(t[: self._top_rows], self._geom), 1e-12)
        )

    def window(
        self, lo: int, hi: int, *, top: bool = False
    ) -> tuple[NDArray[np.complex64], NDArray[np.float64]]:
        """(F, hi - lo, H) spectra view and (hi - lo,) self-match energies of refs lo..hi-1;
        with `top`, of their top `top_rows` rows only ((F, hi - lo, top_rows))."""
        k = hi - lo
        if k > self._capacity:
            raise ValueError(f"spectrum window of {k} exceeds the bank capacity")
        if not (lo >= self._base and hi <= self._base + self._count):
            n = self._n
            new_base = int(min(max(lo - (self._capacity - k) // 4, 0), n - self._capacity))
            new_end = new_base + self._capacity
            old_lo, old_hi = self._base, self._base + self._count
            keep_lo, keep_hi = max(new_base, old_lo), min(new_end, old_hi)
            if keep_lo < keep_hi:
                src = self._data[keep_lo - old_lo : keep_hi - old_lo].copy()
                esrc = self._energy[keep_lo - old_lo : keep_hi - old_lo].copy()
                self._data[keep_lo - new_base : keep_hi - new_base] = src
                self._energy[keep_lo - new_base : keep_hi - new_base] = esrc
            for i in range(new_base, new_end):
                if not keep_lo <= i < keep_hi:
                    self._compute(i, i - new_base)
            self._base, self._count = new_base, self._capacity
        a, b = lo - self._base, hi - self._base
        if top:
            return self._data[a:b, :, : self._top_rows].transpose(1, 0, 2), self._energy[a:b, 1]
        return self._data[a:b].transpose(1, 0, 2), self._energy[a:b, 0]


@dataclass(frozen=True, slots=True, eq=False)
class _Rear:
    """The rear template's geometry, measurement strip columns (panorama columns, and as
    `column_runs`), rows and spectrum banks, one per experience (`core.parallax`; [0] the
    teaching's)."""

    geometry: StripGeometry
    strip_cols: NDArray[np.intp]
    strip_runs: tuple[slice, ...]
    rows: slice
    banks: tuple[_SpectrumBank, ...]


@dataclass(frozen=True, slots=True, eq=False)
class _Match:
    """The ICC of the frame against references lo..hi-1, the best experience per reference.

    Attributes
    ----------
    curves : (R, L) scores per lag of the chosen experience; `mask` (R, L) its peaks.
    peaks : (R,) lag index of the peak nearest the prediction (-1 if none); `scores` (R,)
        its score (0 if none).
    chosen : (R,) the experience used per reference (0 = the teaching).
    best : (E,) the best score of each experience over these references.
    """

    curves: NDArray[np.float32]
    mask: NDArray[np.bool_]
    peaks: NDArray[np.intp]
    scores: NDArray[np.float64]
    chosen: NDArray[np.intp]
    best: NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class _Localised:
    """What localisation produced in one step.

    Attributes
    ----------
    belief : the posterior belief; `distance_m` its along-route estimate (m).
    nearest_index : Matsumoto mode: the nearest reference after the step (ZK: carried over).
    refs : (R,) route indices of the compared references; `curves` (R, L) their ICC scores.
    scores : (R,) score of the peak nearest the prediction (0 if none).
    peaks : (R,) lag index of that peak (-1 if none).
    chosen : (R,) experience used per reference; `best` (E,) each experience's best score.
    """

    belief: Belief
    distance_m: float
    nearest_index: int
    refs: NDArray[np.intp]
    curves: NDArray[np.float32]
    scores: NDArray[np.float64]
    peaks: NDArray[np.intp]
    chosen: NDArray[np.intp]
    best: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class _Sighting:
    """What references A and B showed of the relative orientation (the inputs of Eq. 7).

    Attributes
    ----------
    prior : the predicted Kalman estimate theta_delta (rad, rad^2).
    ref_a, ref_b : route indices of the references behind / in front; u in [0, 1].
    obs_a, obs_b : their observations (NaN theta when no peak).
    sharp : a sharp turn at A or B (observation updates suspended).
    parallax : front-minus-rear shifts against A / B (rad, NaN when not measured).
    travel_m : distance travelled this step (m); `straight_m` since the last sharp turn (m).
    exp_a, exp_b : the experience used at A and at B (0 = the teaching).
    """

    prior: OrientationEstimate
    ref_a: int
    ref_b: int
    u: float
    obs_a: ori.Observation
    obs_b: ori.Observation
    sharp: bool
    parallax: tuple[float, float]
    travel_m: float
    straight_m: float
    exp_a: int = 0
    exp_b: int = 0


@dataclass(frozen=True, slots=True)
class _Judgement:
    """How good localisation is: the best peak score, the belief concentration, the count
    of consecutive poor frames, whether localisation holds and whether the end is reached."""

    best_score: float
    concentration: float
    poor_frames: int
    ok: bool
    at_end: bool


@dataclass(frozen=True, slots=True)
class _Decision:
    """What the controller decided.

    Attributes
    ----------
    command : the velocity command (STOP when `stopped`), without the curvature bias.
    stopped : at the end or lost.
    parallax_rad : the smoothed parallax after the step (rad).
    steer_theta_rad : the angle the steering law zeroed (rad).
    bias_radpm : the integral curvature bias after the step (rad/m).
    """

    command: Twist
    stopped: bool
    parallax_rad: float
    steer_theta_rad: float
    bias_radpm: float


_RAD2_PER_DEG2 = (math.pi / 180.0) ** 2

#: References beyond the compared window whose spectra `Navigator.prefetch` builds.
PREFETCH_AHEAD = 8


def _ref_window(centre: int, k: int, n: int) -> tuple[int, int]:
    lo = int(min(max(centre - k // 2, 0), max(n - k, 0)))
    return lo, min(lo + k, n)


class Navigator:
    """Route follower for one route and one parameter set (see the module docstring).

    Parameters
    ----------
    route : the taught route.
    params : navigation parameters (`params.method` selects "zk" or "matsumoto").
    unwarp_map : remap tables for raw frames; without it `step` takes panoramas only.
    experiences : further sightings of the route's places (`core.experiences`), aligned
        with its references; the teaching is experience 0, these 1..E-1 in order.
    """

    def __init__(
        self,
        route: Route,
        params: NavParams,
        unwarp_map: UnwarpMap | None = None,
        *,
        experiences: tuple[Experience, ...] = (),
    ) -> None:
        if not isinstance(route, Route):
            raise TypeError(f"route must be a core.route.Route, got {type(route).__name__}")
        if not isinstance(params, NavParams):
            raise TypeError(f"params must be a NavParams, got {type(params).__name__}")
        ip = params.image
        if ip.patch_px != route.patch_px or ip.template_fov_deg != route.template_fov_deg:
            raise ValueError(
                f"route was built with patch {route.patch_px} px and a "
                f"{route.template_fov_deg} deg template; params have {ip.patch_px} px, "
                f"{ip.template_fov_deg} deg"
            )
        self._pano_shape = (route.panorama_height, route.panorama_width)
        if unwarp_map is not None and unwarp_map.panorama_shape != self._pano_shape:
            raise ValueError(
                f"unwarp map makes {unwarp_map.panorama_shape} panoramas, the route has "
                f"{self._pano_shape}"
            )
        experiences = tuple(experiences)
        for exp in experiences:
            if not isinstance(exp, Experience):
                raise TypeError(f"experiences must be Experience, got {type(exp).__name__}")
            exp.check_against(route)
        self.route = route
        self.params = params
        self.unwarp_map = unwarp_map
        self.experiences = experiences
        self._geom = strip_geometry(route.panorama_width, ip)
        self._src_cols = strip_source_cols(route.panorama_width, ip)
        self._strip_map = (
            unwarp_map.select_columns(self._src_cols) if unwarp_map is not None else None
        )
        self._strip_runs = column_runs(self._geom.strip_cols)
        #: the panorama rows the frontal templates and strips keep (`ImageParams.template_rows`)
        self._front_rows = template_rows(route.panorama_height, ip)
        #: the top rows whose ICC gives the orientation observations, None for every
        #: template row (`ImageParams.orientation_rows`)
        self._orient_rows: int | None = (
            ip.orientation_rows if 0 < ip.orientation_rows < self._front_rows.stop else None
        )
        self._half_window = peak_half_window(params.icc, self._geom.deg_per_px)
        capacity = max(40, 2 * params.icc.n_references)
        self._bank = _SpectrumBank(
            route.n_references, self._front_rows.stop, self._geom,
            lambda i: route.template(i, ip), capacity, self._orient_rows,
        )
        width = route.panorama_width

        def front_template(src: Experience) -> Callable[[int], NDArray[np.float32]]:
            return lambda i: weighted_template(src.references.front(i, i + 1)[0], ip, width)

        #: one bank per experience, [0] the teaching's
        self._banks: tuple[_SpectrumBank, ...] = (self._bank, *(
            _SpectrumBank(
                route.n_references, self._front_rows.stop, self._geom, front_template(exp),
                capacity, self._orient_rows,
            )
            for exp in experiences
        ))
        #: (E, N) heading offset of each experience's references (rad; row 0 zeros)
        self._offsets = np.stack(
            [np.zeros(route.n_references), *(exp.offsets_rad for exp in experiences)]
        ).astype(np.float64)
        # the rear template (core.parallax): ZK only, when the route has rear strips
        self._rear: _Rear | None = None
        if params.method == "zk" and params.parallax.gain > 0 and route.has_rear:
            rp = route.rear_image_params(ip)
            rg = strip_geometry(route.panorama_width, rp)
            rows = par.rear_rows(route.panorama_height, params.parallax)
            rear_cols = (rg.strip_cols + par.rear_offset(route.panorama_width)) % (
                route.panorama_width
            )

            def rear_template(src: Experience) -> Callable[[int], NDArray[np.float32]]:
                return lambda i: weighted_template(
                    src.references.rear(i, i + 1)[0], rp, width
                )[rows]

            self._rear = _Rear(
                geometry=rg,
                strip_cols=rear_cols,
                strip_runs=column_runs(rear_cols),
                rows=rows,
                banks=(
                    _SpectrumBank(
                        route.n_references, rows.stop, rg,
                        lambda i: route.rear_template(i, ip)[rows], 2 + 2 * PREFETCH_AHEAD,
                    ),
                    *(
                        _SpectrumBank(
                            route.n_references, rows.stop, rg, rear_template(exp),
                            2 + 2 * PREFETCH_AHEAD,
                        )
                        for exp in experiences
                    ),
                ),
            )
        d = route.distances_m
        # strictly increasing abscissae for interpolation (references may share a distance)
        self._ref_d = d + np.arange(d.shape[0]) * 1e-9
        self._ref_theta = route.poses[:, 2].copy()
        self._ref_d_list: list[float] = self._ref_d.tolist()
        self._ref_theta_list: list[float] = self._ref_theta.tolist()
        # each frame is unwarped and normalised only down to the rows the templates keep and
        # half a patch below them (their normalisation windows): the same values as the whole
        # panorama's on the rows kept, so the result is too (`core.previous` checks it)
        kept = max(self._front_rows.stop, self._rear.rows.stop if self._rear else 0)
        self._frame_rows = min(route.panorama_height, kept + ip.patch_px // 2)
        self._frame_map = (
            unwarp_map.select_rows(self._frame_rows) if unwarp_map is not None else None
        )
        self._frame_strip_map = (
            self._strip_map.select_rows(self._frame_rows) if self._strip_map is not None
            else None
        )
        self._lags_deg = self._geom.lags_deg()
        self._lag_centre = float(self._geom.search_px)
        self._lag_per_rad = math.degrees(1.0) / self._geom.deg_per_px
        self._rows = np.arange(max(capacity, 2))

    # ------------------------------------------------------------------ helpers
    @property
    def frame_rows(self) -> int:
        """Rows of each panorama the step unwarps and normalises (px, from the top): those
        the templates keep and half a patch below them (their normalisation windows)."""
        return self._frame_rows

    def virtual_heading(self, distance_m: float) -> float:
        """Teaching heading of the virtual reference at `distance_m` (rad): the linear
        interpolation of the reference headings (the theta'_alpha of Eq. 6-7)."""
        d, th = self._ref_d_list, self._ref_theta_list
        i = bisect_right(d, distance_m) - 1
        if i < 0:
            return th[0]
        if i >= len(d) - 1:
            return th[-1]
        f = (distance_m - d[i]) / (d[i + 1] - d[i])
        return th[i] + f * (th[i + 1] - th[i])

    def _segment(self, distance_m: float) -> tuple[int, int, float]:
        """References A (behind), B (in front) and u in [0, 1] at `distance_m`."""
        d = self._ref_d_list
        a = min(max(bisect_right(d, distance_m) - 1, 0), len(d) - 2)
        da, db = d[a], d[a + 1]
        u = min(max((distance_m - da) / (db - da), 0.0), 1.0) if db > da else 0.0
        return a, a + 1, u

    def _curves(
        self, lo: int, hi: int, meas: NDArray[np.complex64], experience: int = 0
    ) -> NDArray[np.float32]:
        spectra, energy = self._banks[experience].window(lo, hi)
        raw = correlate_spectra(spectra, meas, self._geom)
        out: NDArray[np.float32] = (raw / energy[:, None]).astype(np.float32)
        return out

    def _window_lags(self, heading_rad: float, lo: int, hi: int) -> NDArray[np.float64]:
        """Lag (fractional index) where the peak of each reference lo..hi-1 is expected,
        given theta_delta + the virtual reference's heading (`heading_rad`, rad)."""
        expected = heading_rad - self._ref_theta[lo:hi]
        lag: NDArray[np.float64] = expected * self._lag_per_rad + self._lag_centre
        return lag

    def _offset_lags(
        self, lags: NDArray[np.float64], refs: NDArray[np.intp], experiences: NDArray[np.intp]
    ) -> NDArray[np.float64]:
        """`lags` predicted against the teaching, moved to where each reference's peak is
        expected against experience `experiences` (its heading offset: the experience frame
        was turned by it, so the shift against it is smaller by it)."""
        if not self.experiences:
            return lags
        out: NDArray[np.float64] = (
            lags - self._offsets[experiences, refs] * self._lag_per_rad
        )
        return out

    def _match(
        self, lo: int, hi: int, meas: NDArray[np.complex64], lags: NDArray[np.float64]
    ) -> _Match:
        """ICC against references lo..hi-1 of every experience, the peaks nearest `lags`
        (predicted against the teaching), and per reference the best experience."""
        rows = self._rows[: hi - lo]
        found = []
        for e in range(len(self._banks)):
            curves = self._curves(lo, hi, meas, e)
            mask = find_peaks(curves, self._half_window)
            exp_lags = lags if e == 0 else lags - self._offsets[e, lo:hi] * self._lag_per_rad
            idx = nearest_peaks(mask, exp_lags)
            scores = np.where(idx >= 0, curves[rows, np.maximum(idx, 0)], 0.0).astype(np.float64)
            found.append((curves, mask, idx, scores))
        if len(found) == 1:
            curves, mask, idx, scores = found[0]
            best = np.array([scores.max() if scores.size else 0.0])
            return _Match(curves, mask, idx, scores, np.zeros(hi - lo, np.intp), best)
        all_scores = np.stack([f[3] for f in found])
        chosen = np.argmax(all_scores, axis=0).astype(np.intp)  # ties: the lower index
        best = all_scores.max(axis=1) if all_scores.shape[1] else np.zeros(len(found))
        return _Match(
            curves=np.stack([f[0] for f in found])[chosen, rows],
            mask=np.stack([f[1] for f in found])[chosen, rows],
            peaks=np.stack([f[2] for f in found])[chosen, rows],
            scores=all_scores[chosen, rows],
            chosen=chosen,
            best=best,
        )

    def _orientation_view(
        self,
        first: int,
        experiences: NDArray[np.intp],
        meas: NDArray[np.complex64],
        curves: NDArray[np.float32],
        mask: NDArray[np.bool_],
    ) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
        """ICC curves and peak masks of references first, first + 1, ... (one per entry of
        `experiences`, each against that experience) for the orientation observations: over
        the top `orientation_rows` rows, or `curves` and `mask` themselves (every template
        row) when that option is off."""
        n = self._orient_rows
        if n is None:
            return curves, mask
        top = meas[:, :n]
        k = experiences.shape[0]
        if k and bool(np.all(experiences == experiences[0])):
            spectra, energy = self._banks[int(experiences[0])].window(first, first + k, top=True)
            out = correlate_spectra(spectra, top, self._geom) / energy[:, None]
        else:
            out = np.empty(curves.shape, np.float64)
            for j, e in enumerate(experiences.tolist()):
                spectra, energy = self._banks[e].window(first + j, first + j + 1, top=True)
                out[j] = correlate_spectra(spectra, top, self._geom)[0] / energy[0]
        top_curves = out.astype(np.float32)
        return top_curves, find_peaks(top_curves, self._half_window)

    def _orientation_peaks(
        self,
        mask: NDArray[np.bool_],
        top_mask: NDArray[np.bool_],
        predicted: NDArray[np.float64],
    ) -> NDArray[np.intp]:
        """(K,) lag index of each orientation observation's peak on the `top_mask` curves:
        the peak over every template row (`mask`) nearest the prediction chooses, the
        orientation rows' peak nearest it is fitted. Identity of masks: every row."""
        peaks = nearest_peaks(mask, predicted)
        if top_mask is mask:
            return peaks
        return anchored_peaks(top_mask, peaks, predicted)

    def _observe_at(
        self, curve: NDArray[np.float32], peak: int, experience: int, ref: int
    ) -> ori.Observation:
        """theta_delta (rad, rad^2) seen through the peak `peak` of reference `ref`'s curve
        against `experience`: the fitted shift plus the experience's heading offset."""
        shift_deg, _h, _a2, var_deg2 = fit_peak_at(curve, peak, self._geom, self.params.icc)
        theta = math.radians(shift_deg)
        if experience:
            theta += float(self._offsets[experience, ref])
        return ori.Observation(theta, var_deg2 * _RAD2_PER_DEG2)

    # --------------------------------------------------------------------- API
    def initial_state(
        self,
        start_distance_m: float = 0.0,
        *,
        start_sigma_m: float = 0.0,
        theta_delta_rad: float = 0.0,
    ) -> NavState:
        """State at `start_distance_m` along the route, relative orientation
        `theta_delta_rad` (default 0: heading aligned, as the paper's repeat starts).

        `start_sigma_m` > 0 spreads the initial belief as a Gaussian (an uncertain start).
        A measured `theta_delta_rad` (`core.global_localisation`) is ours.
        """
        if not (isinstance(start_distance_m, int | float) and math.isfinite(start_distance_m)):
            raise ValueError(f"start_distance_m must be finite, got {start_distance_m!r}")
        if not (isinstance(theta_delta_rad, int | float) and math.isfinite(theta_delta_rad)):
            raise ValueError(f"theta_delta_rad must be finite, got {theta_delta_rad!r}")
        start = float(min(max(start_distance_m, 0.0), self.route.length_m))
        belief = loc.initial_belief(
            self.route.length_m, self.params.localisation, start, start_sigma_m
        )
        var = math.radians(math.sqrt(self.params.orientation.initial_variance_deg2)) ** 2
        a, _, _ = self._segment(start)
        if self.params.method == "zk":
            start = loc.estimate_distance_m(
                belief, self.params.localisation, self.route.length_m
            )
        return NavState(
            belief=belief,
            orientation=OrientationEstimate(float(theta_delta_rad), var),
            distance_m=start,
            nearest_index=a,
        )

    @property
    def n_experiences(self) -> int:
        """E: the teaching plus the experiences."""
        return len(self._banks)

    @property
    def spectra_built(self) -> int:
        """Template spectra computed so far, front and rear, every experience (a cache
        statistic)."""
        banks = list(self._banks) + ([] if self._rear is None else list(self._rear.banks))
        return sum(b.built for b in banks)

    def prefetch(self, state: NavState, ahead: int = PREFETCH_AHEAD) -> None:
        """Build the template spectra the next steps from `state` will need: the compared
        window and `ahead` references beyond it, front and rear.

        Memoisation only (results never depend on it); call it between frames, after the
        command went out, so that the step itself seldom builds a spectrum.
        """
        n = self.route.n_references
        if self.params.method == "matsumoto":
            j = state.nearest_index
            for bank in self._banks:
                bank.window(j, min(j + 2 + ahead, n))
            return
        centre = bisect_right(self._ref_d_list, state.distance_m)
        lo, hi = _ref_window(centre, self.params.icc.n_references, n)
        for bank in self._banks:
            bank.window(lo, min(hi + ahead, n, lo + bank.capacity))
        if self._rear is not None:
            a, _b, _u = self._segment(state.distance_m)
            for bank in self._rear.banks:
                bank.window(a, min(a + 2 + ahead, n, a + bank.capacity))

    def reset(self) -> NavState:
        """Drop cached spectra and return `initial_state()`."""
        for bank in self._banks:
            bank.clear()
        if self._rear is not None:
            for bank in self._rear.banks:
                bank.clear()
        return self.initial_state()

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
                unwarp(image, self._frame_strip_map) if raw and self._frame_strip_map
                else image[: self._frame_rows, self._src_cols]
            )
        else:  # front and rear strips cover every column: unwarp and normalise the top
            # `frame_rows` of the panorama once, for both
            pano = (
                unwarp(image, self._frame_map) if raw and self._frame_map
                else image[: self._frame_rows]
            )
            norm = normalise_patches(pano, self.params.image)
            rear = self._rear
            rear_strip = take_columns(norm, rear.strip_runs, rear.rows)
            rear_meas = measurement_spectrum(rear_strip, rear.geometry)
            meas = measurement_spectrum(
                take_columns(norm, self._strip_runs, self._front_rows), self._geom
            )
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
        heading_pred = self.virtual_heading(d_pred)
        dtheta_ref = heading_pred - self.virtual_heading(d_prev)
        orient = ori.predict(
            state.orientation, odom.dtheta_rad, dtheta_ref, odom.left_m, odom.right_m,
            p.orientation,
        )

        # ICC against the references around the predicted position
        centre = bisect_right(self._ref_d_list, d_pred)
        lo, hi = _ref_window(centre, p.icc.n_references, route.n_references)
        refs = np.arange(lo, hi)
        lags = self._window_lags(orient.theta_rad + heading_pred, lo, hi)
        match = self._match(lo, hi, meas, lags)
        curves, mask, scores = match.curves, match.mask, match.scores

        # Markov observation
        belief = loc.observe(belief, route.distances_m[lo:hi], scores, p.localisation)
        d_est = loc.estimate_distance_m(belief, p.localisation, length)
        # the virtual reference moved with the estimate: keep the heading consistent
        heading_est = self.virtual_heading(d_est)
        orient = OrientationEstimate(orient.theta_rad + heading_pred - heading_est, orient.var_rad2)

        # relative orientation from references A and B (Eq. 7)
        a, b, u = self._segment(d_est)
        ab = np.array([a, b], np.intp)
        ab_lags = self._window_lags(orient.theta_rad + heading_est, a, b + 1)
        if lo <= a and b < hi:
            ab_curves = curves[a - lo : b - lo + 1]
            ab_mask = mask[a - lo : b - lo + 1]
            ab_exp = match.chosen[a - lo : b - lo + 1]
        else:  # the estimate left the compared window (rare): correlate A and B too
            ab_match = self._match(a, b + 1, meas, ab_lags)
            ab_curves, ab_mask, ab_exp = ab_match.curves, ab_match.mask, ab_match.chosen
        top_curves, top_mask = self._orientation_view(a, ab_exp, meas, ab_curves, ab_mask)
        ab_peaks = self._orientation_peaks(
            ab_mask, top_mask, self._offset_lags(ab_lags, ab, ab_exp)
        )
        ab_curves = top_curves
        exp_ab = (int(ab_exp[0]), int(ab_exp[1]))
        obs = [
            self._observe_at(ab_curves[k], int(ab_peaks[k]), exp_ab[k], int(ab[k]))
            for k in range(2)
        ]
        sharp = bool(route.sharp_turn[a] or route.sharp_turn[b])
        straight = par.straight_after(state.straight_m, sharp, travel)
        parallax = (math.nan, math.nan)
        if rear_meas is not None and par.measuring(straight, p.parallax):
            parallax = self._parallax(a, rear_meas, obs, state.parallax_rad, exp_ab)
        located = _Localised(
            belief, d_est, state.nearest_index, refs, curves, scores, match.peaks,
            match.chosen, match.best,
        )
        sighting = _Sighting(
            orient, a, b, u, obs[0], obs[1], sharp, parallax, travel, straight, *exp_ab
        )
        return self._finish(state, located, sighting)

    def _parallax(
        self,
        a: int,
        rear_meas: NDArray[np.complex64],
        front: list[ori.Observation],
        previous_rad: float,
        experiences: tuple[int, int] = (0, 0),
    ) -> tuple[float, float]:
        """Front-minus-rear shifts (rad) against references A = a and B = a + 1 (each of
        its experience in `experiences`): the rear peak nearest to where the front shift
        and the previous parallax put it. Front and rear shifts are against the same
        experience frame, so its heading offset cancels in their difference."""
        rear = self._rear
        assert rear is not None
        ea, eb = experiences
        if ea == eb:
            spectra, energy = rear.banks[ea].window(a, a + 2)
            curves = correlate_spectra(spectra, rear_meas, rear.geometry) / energy[:, None]
        else:
            parts = []
            for k, e in enumerate(experiences):
                spectra, energy = rear.banks[e].window(a + k, a + k + 1)
                parts.append(
                    correlate_spectra(spectra, rear_meas, rear.geometry) / energy[:, None]
                )
            curves = np.concatenate(parts)
        mask = find_peaks(curves.astype(np.float32), self._half_window)
        lag_per_rad = math.degrees(1.0) / rear.geometry.deg_per_px
        front_rad = np.array([ob.theta_rad for ob in front])
        if ea or eb:  # the shifts against the experience frames
            front_rad = front_rad - self._offsets[[ea, eb], [a, a + 1]]
        preds = (front_rad - previous_rad) * lag_per_rad + rear.geometry.search_px
        peaks = nearest_peaks(mask, np.where(np.isfinite(preds), preds, 0.0))
        out = []
        for k, ob in enumerate(front):
            if not math.isfinite(ob.theta_rad):
                out.append(math.nan)
                continue
            shift_deg = fit_peak_at(curves[k], int(peaks[k]), rear.geometry, self.params.icc)[0]
            out.append(float(front_rad[k]) - math.radians(shift_deg))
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
        # predicted shift against each reference relative to the current one (u = 0)
        expected = state.orientation.theta_rad + self._ref_theta[j] - self._ref_theta[refs]
        lags = np.degrees(expected) / self._geom.deg_per_px + self._geom.search_px
        match = self._match(lo, hi, meas, lags)
        curves, idx, scores = match.curves, match.peaks, match.scores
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
        exp_a = int(match.chosen[k])
        peak_a = int(idx[k])
        curve_a, mask_a = self._orientation_view(
            new_j, match.chosen[k : k + 1], meas, curves[k : k + 1], match.mask[k : k + 1]
        )
        if self._orient_rows is not None:
            a_lag = self._offset_lags(
                lags[k : k + 1], np.array([new_j], np.intp), match.chosen[k : k + 1]
            )
            peak_a = int(anchored_peaks(mask_a, idx[k : k + 1], a_lag)[0])
        obs_a = self._observe_at(curve_a[0], peak_a, exp_a, new_j)
        belief = loc.initial_belief(route.length_m, p.localisation, d)
        b = min(new_j + 1, n - 1)
        exp_b = int(match.chosen[b - lo]) if lo <= b < hi else 0
        sharp = bool(route.sharp_turn[new_j])
        located = _Localised(
            belief, d, new_j, refs, curves, scores, idx, match.chosen, match.best
        )
        sighting = _Sighting(
            orient, new_j, b, 0.0, obs_a, ori.NO_OBSERVATION, sharp, (math.nan, math.nan),
            odom.distance_m, state.straight_m, exp_a, exp_b,
        )
        return self._finish(state, located, sighting)

    # ------------------------------------------------------------------ common
    def _finish(
        self, state: NavState, located: _Localised, sighting: _Sighting
    ) -> tuple[NavState, StepOutput]:
        """Orientation update, quality judgement and control on top of localisation."""
        update = self._orient(sighting)
        judged = self._judge(state, located)
        decision = self._decide(state, sighting, update, judged)
        new_state = NavState(
            belief=located.belief,
            orientation=update.estimate,
            distance_m=located.distance_m,
            nearest_index=located.nearest_index,
            poor_frames=judged.poor_frames,
            steps=state.steps + 1,
            parallax_rad=decision.parallax_rad,
            straight_m=sighting.straight_m,
            steer_bias_radpm=decision.bias_radpm,
        )
        out = StepOutput(
            command=decision.command,
            progress=float(min(max(located.distance_m / self.route.length_m, 0.0), 1.0)),
            at_end=judged.at_end,
            localisation_ok=judged.ok,
            diagnostics=self._diagnostics(located, sighting, update, judged, decision),
            curvature_radpm=0.0 if decision.stopped else decision.bias_radpm,
        )
        return new_state, out

    def _orient(self, sighting: _Sighting) -> ori.UpdateResult:
        """The Kalman observation update (Eq. 7), skipped in sharp turns (Section IV-F); a
        non-finite posterior falls back to theta_delta 0 with the prior's variance (or 1)."""
        prior = sighting.prior
        if sighting.sharp:
            result = ori.UpdateResult(prior, False, False, math.nan, math.nan, False)
        else:
            result = ori.update(
                prior, sighting.obs_a, sighting.obs_b, sighting.u, self.params.orientation
            )
        est = result.estimate
        if math.isfinite(est.theta_rad) and math.isfinite(est.var_rad2):
            return result
        var = prior.var_rad2 if math.isfinite(prior.var_rad2) else 1.0
        return replace(result, estimate=OrientationEstimate(0.0, var))

    def _judge(self, state: NavState, located: _Localised) -> _Judgement:
        """Localisation quality (`core.params.QualityParams`) and the end-of-route test."""
        q = self.params.quality
        best = float(located.scores.max()) if located.scores.size else 0.0
        concentration = located.belief.concentration(q.concentration_radius_m)
        poor = best < q.min_peak_score or concentration < q.min_concentration
        poor_frames = state.poor_frames + 1 if poor else 0
        at_end = located.distance_m >= self.route.length_m - q.end_tolerance_m
        return _Judgement(best, concentration, poor_frames, poor_frames < q.lost_after_frames,
                          at_end)

    def _decide(
        self,
        state: NavState,
        sighting: _Sighting,
        update: ori.UpdateResult,
        judged: _Judgement,
    ) -> _Decision:
        """Parallax smoothing, the steering law and its integral bias (`core.steering`)."""
        p = self.params
        sharp, travel_m, u = sighting.sharp, sighting.travel_m, sighting.u
        theta = update.estimate.theta_rad
        # held through frames without a peak; a sharp turn resets it (core.parallax)
        parallax = 0.0 if sharp else state.parallax_rad
        steer = theta
        if self._rear is not None and not sharp:
            weights = ((1.0 - u) if update.gate_a else 0.0, u if update.gate_b else 0.0)
            parallax = par.smooth(
                parallax, list(zip(sighting.parallax, weights, strict=True)), travel_m,
                p.parallax,
            )
            steer = par.steering_angle(theta, parallax, p.parallax)
        stopped = judged.at_end or not judged.ok
        command = STOP if stopped else steering_command(steer, sharp, p.steering)
        # integral action (core.steering): ZK only; held in turns, while stopped and until
        # the parallax is measured again after a turn
        bias = state.steer_bias_radpm
        learn = p.method == "zk" and not (sharp or stopped) and travel_m > 0
        if learn and par.measuring(sighting.straight_m, p.parallax):
            bias = integrate_bias(bias, steer, travel_m, p.steering)
        return _Decision(command, stopped, parallax, steer, bias)

    def _diagnostics(
        self,
        located: _Localised,
        sighting: _Sighting,
        update: ori.UpdateResult,
        judged: _Judgement,
        decision: _Decision,
    ) -> StepDiagnostics:
        idx = located.peaks
        shifts = np.where(
            idx >= 0, (idx - self._geom.search_px) * self._geom.deg_per_px, np.nan
        ).astype(np.float64)
        obs_a, obs_b = sighting.obs_a, sighting.obs_b
        return StepDiagnostics(
            belief=located.belief.p,
            state_distances_m=loc.state_positions_m(located.belief, self.params.localisation),
            ref_indices=located.refs,
            icc_curves=located.curves,
            lags_deg=self._lags_deg,
            peak_scores=located.scores,
            peak_shifts_deg=shifts,
            ref_a=sighting.ref_a,
            ref_b=sighting.ref_b,
            u=sighting.u,
            theta_a_rad=obs_a.theta_rad,
            theta_b_rad=obs_b.theta_rad,
            var_a_rad2=obs_a.var_rad2,
            var_b_rad2=obs_b.var_rad2,
            gate_a=update.gate_a,
            gate_b=update.gate_b,
            observed=update.applied,
            theta_delta_rad=update.estimate.theta_rad,
            theta_var_rad2=update.estimate.var_rad2,
            sharp_turn=sighting.sharp,
            distance_m=located.distance_m,
            concentration=judged.concentration,
            best_score=judged.best_score,
            parallax_a_rad=sighting.parallax[0],
            parallax_b_rad=sighting.parallax[1],
            parallax_rad=decision.parallax_rad,
            steer_theta_rad=decision.steer_theta_rad,
            steer_bias_radpm=decision.bias_radpm,
            ref_experiences=located.chosen,
            experience_a=sighting.exp_a,
            experience_b=sighting.exp_b,
            experience_best=located.best,
        )
