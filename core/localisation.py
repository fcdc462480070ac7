"""Markov localisation along the route (paper Section IV-E).

The state is the distance from the route start, discretised every `state_spacing_m`
(7 cm). Only a window of states around the most likely one is kept (`window_half_m` either
side); the rest hold probability zero, so each update costs the same on any route length.

Prediction: travel is accumulated in `Belief.pending_m`; once it exceeds one state spacing
the belief shifts by whole states and is blurred by a Gaussian whose variance grows with the
distance moved (odometry error ~ Gaussian). Mass pushed past either end of the route stays
on the end state.
Observation: one ICC score per reference (the peak nearest the predicted orientation),
linearly interpolated to the states between references, normalised to sum to one, plus a
constant (`observation_constant / K` for a window of K states), renormalised, multiplied
into the belief and normalised.
After each step the window is re-centred on the mode.

Two options of ours (`LocalisationParams`, both on by default since issue 17, which
re-ran the evaluation with them): `observe_with_pending` evaluates the observation where
the shifted belief puts the robot (state distance + pending travel) instead of at the bare
state distances, and `estimate="local_mean"` reads the along-route estimate as the mean of
the states near the mode instead of the mode itself (`estimate_distance_m`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from core.params import LocalisationParams

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class Belief:
    """A window of the along-route belief.

    Attributes
    ----------
    offset : global index of the first window state.
    p : (K,) float64 probabilities of the window states (sum 1, >= 0).
    spacing_m : distance between states (m).
    n_states : number of states on the whole route.
    pending_m : travel not yet applied by a prediction (m, |pending| < spacing).
    """

    offset: int
    p: F64
    spacing_m: float
    n_states: int
    pending_m: float = 0.0

    @property
    def size(self) -> int:
        return int(self.p.shape[0])

    def distances_m(self) -> F64:
        """(K,) along-route distance of each window state (m)."""
        out: F64 = (self.offset + np.arange(self.size, dtype=np.float64)) * self.spacing_m
        return out

    def mode_index(self) -> int:
        """Global index of the most likely state."""
        return self.offset + int(np.argmax(self.p))

    def mode_distance_m(self) -> float:
        """Distance of the most likely state (m)."""
        return self.mode_index() * self.spacing_m

    def mean_distance_m(self) -> float:
        """Expected distance over the window (m)."""
        return float(np.dot(self.p, self.distances_m()))

    def concentration(self, radius_m: float) -> float:
        """Probability mass within `radius_m` of the mode."""
        r = math.floor(radius_m / self.spacing_m + 1e-9)
        m = int(np.argmax(self.p))
        return float(self.p[max(0, m - r) : m + r + 1].sum())


def estimate_distance_m(belief: Belief, params: LocalisationParams, length_m: float) -> float:
    """Along-route estimate (m, clipped to [0, `length_m`]): the mode, or with
    `params.estimate == "local_mean"` the mean of the states within
    `params.estimate_radius_states` of it, plus the pending travel.

    At a route end the neighbourhood is cut by the window, so the mean there is one-sided,
    towards the route: deliberately. The prediction folds mass pushed past the end onto the
    end state, which pulls the mode outwards before the robot gets there; the one-sided mean
    pulls back. Measured on the network group's missions (README): a neighbourhood narrowed
    to stay symmetric (down to the mode on the end state) gave a hand-over max of 11.3 cm
    where the one-sided mean gave 9.0-9.2 cm in three invocations."""
    centre = belief.mode_distance_m()
    if params.estimate == "local_mean":
        m = int(np.argmax(belief.p))
        r = params.estimate_radius_states
        lo, hi = max(0, m - r), min(belief.size, m + r + 1)
        near = belief.p[lo:hi]
        total = float(near.sum())
        shift = float(np.dot(near, np.arange(lo - m, hi - m))) / total if total > 0 else 0.0
        if math.isfinite(shift):  # (a NaN belief keeps the mode)
            centre = (belief.offset + m + shift) * belief.spacing_m
    return min(max(centre + belief.pending_m, 0.0), length_m)


def state_positions_m(belief: Belief, params: LocalisationParams) -> F64:
    """(K,) where each window state puts the robot (m): its distance, plus the pending travel
    with `params.observe_with_pending` (the observation is evaluated there)."""
    at = belief.distances_m()
    if params.observe_with_pending:
        at = at + belief.pending_m
    return at


def n_states_for(length_m: float, spacing_m: float) -> int:
    """Number of states covering [0, length_m] at `spacing_m`."""
    if not (math.isfinite(length_m) and length_m > 0):
        raise ValueError(f"route length must be positive and finite, got {length_m!r}")
    return math.floor(length_m / spacing_m + 1e-9) + 1


def window_size(n_states: int, params: LocalisationParams) -> int:
    """Window length K: 2 * ceil(window_half_m / spacing) + 1, at most the route's states."""
    half = math.ceil(params.window_half_m / params.state_spacing_m - 1e-9)
    return min(2 * half + 1, n_states)


def _window_around(centre: int, k: int, n_states: int) -> int:
    return int(min(max(centre - k // 2, 0), n_states - k))


def initial_belief(
    length_m: float,
    params: LocalisationParams,
    start_distance_m: float = 0.0,
    start_sigma_m: float = 0.0,
) -> Belief:
    """Belief at the start: all mass on the state nearest `start_distance_m`, or (ours, an
    extension for an uncertain start placement) a Gaussian of `start_sigma_m` around it,
    cut to the window. There is no global localisation (as in the paper)."""
    if not math.isfinite(start_distance_m):
        raise ValueError(f"start_distance_m must be finite, got {start_distance_m!r}")
    if not (math.isfinite(start_sigma_m) and start_sigma_m >= 0):
        raise ValueError(f"start_sigma_m must be finite and >= 0, got {start_sigma_m!r}")
    n = n_states_for(length_m, params.state_spacing_m)
    k = window_size(n, params)
    start = int(min(max(round(start_distance_m / params.state_spacing_m), 0), n - 1))
    offset = _window_around(start, k, n)
    # with the observation at the pending travel, the pending travel holds the start's
    # offset from its state (so state + pending is the start); without, it starts at 0
    pending = (
        min(max(start_distance_m, 0.0), length_m) - start * params.state_spacing_m
        if params.observe_with_pending
        else 0.0
    )
    if start_sigma_m > 0:
        d = (offset + np.arange(k)) * params.state_spacing_m
        p = np.exp(-0.5 * ((d - start * params.state_spacing_m) / start_sigma_m) ** 2)
        p /= p.sum()
    else:
        p = np.zeros(k)
        p[start - offset] = 1.0
    return Belief(
        offset=offset, p=p, spacing_m=params.state_spacing_m, n_states=n, pending_m=pending
    )


@lru_cache(maxsize=256)
def gaussian_kernel(sigma_states: float) -> F64:
    """Normalised Gaussian kernel (radius ceil(3 sigma)); [1.0] for sigma ~ 0. Cached:
    the returned array is read-only."""
    if sigma_states < 1e-6:
        one = np.ones(1)
        one.setflags(write=False)
        return one
    r = max(1, math.ceil(3.0 * sigma_states))
    x = np.arange(-r, r + 1, dtype=np.float64)
    k: F64 = np.exp(-0.5 * (x / sigma_states) ** 2)
    out: F64 = k / k.sum()
    out.setflags(write=False)
    return out


def _recentre(offset: int, p: F64, k: int, n_states: int) -> tuple[int, F64]:
    """Cut a window of k states around the mode of (offset, p) and renormalise.

    p may extend beyond the route ends (offset < 0 or past n_states): that mass is folded
    onto the end states first.
    """
    lo, hi = offset, offset + p.shape[0]
    if lo < 0 or hi > n_states:
        a, b = max(lo, 0), min(hi, n_states)
        if a >= b:  # everything fell off one end
            q = np.zeros(1)
            q[0] = 1.0
            a = 0 if hi <= 0 else n_states - 1
            p, offset = q, a
        else:
            q = p[a - lo : b - lo].copy()
            q[0] += p[: a - lo].sum()
            q[-1] += p[b - lo :].sum()
            p, offset = q, a
    mode = offset + int(np.argmax(p))
    new_off = _window_around(mode, k, n_states)
    out = np.zeros(k)
    a, b = max(new_off, offset), min(new_off + k, offset + p.shape[0])
    out[a - new_off : b - new_off] = p[a - offset : b - offset]
    total = out.sum()
    if not total > 0:
        out[mode - new_off] = 1.0
        total = 1.0
    return new_off, out / total


def predict(belief: Belief, travelled_m: float, params: LocalisationParams) -> Belief:
    """Odometry prediction: shift by whole states once travel exceeds a spacing, then blur.

    Parameters
    ----------
    belief : the current belief.
    travelled_m : distance travelled along the route since the last call (m, signed).
    params : localisation parameters (`odometry_sigma_per_sqrt_m`).
    """
    if not math.isfinite(travelled_m):
        raise ValueError(f"travelled_m must be finite, got {travelled_m!r}")
    pending = belief.pending_m + travelled_m
    shift = int(pending / belief.spacing_m)  # truncates towards zero
    if shift == 0:
        return replace(belief, pending_m=pending)
    pending -= shift * belief.spacing_m
    moved = abs(shift) * belief.spacing_m
    sigma = params.odometry_sigma_per_sqrt_m * math.sqrt(moved) / belief.spacing_m
    kernel = gaussian_kernel(sigma)
    r = kernel.shape[0] // 2
    blurred = np.convolve(belief.p, kernel)  # covers offset + shift - r ...
    offset, p = _recentre(belief.offset + shift - r, blurred, belief.size, belief.n_states)
    return Belief(offset, p, belief.spacing_m, belief.n_states, pending)


def state_likelihood(
    state_distances_m: F64,
    ref_distances_m: F64,
    ref_scores: F64,
    params: LocalisationParams,
) -> F64:
    """Observation likelihood of each window state from per-reference ICC scores.

    Scores (clipped at 0) are interpolated linearly between the references behind and in
    front of each state (held constant beyond the first / last reference), normalised to
    sum to one, a constant `observation_constant / K` is added and the result normalised.
    All-zero scores give a uniform likelihood.
    """
    scores = np.asarray(ref_scores, np.float64)
    xd = np.asarray(ref_distances_m, np.float64)
    if xd.shape != scores.shape or xd.ndim != 1 or xd.shape[0] < 1:
        raise ValueError("ref_distances_m and ref_scores must be equal (R >= 1,) arrays")
    scores = np.maximum(scores, 0.0)  # NaN propagates here and is zeroed below
    scores[~np.isfinite(scores)] = 0.0
    # np.interp needs increasing abscissae; references at equal distance get tied apart
    xd = xd + np.arange(xd.shape[0]) * 1e-9
    s = np.interp(state_distances_m, xd, scores)
    k = s.shape[0]
    if params.score_power != 1.0:
        s = s ** params.score_power
    total = s.sum()
    if not total > 0:
        return np.full(k, 1.0 / k)
    lik = s / total + params.observation_constant / k
    out: F64 = lik / lik.sum()
    return out


def observe(
    belief: Belief,
    ref_distances_m: F64,
    ref_scores: F64,
    params: LocalisationParams,
) -> Belief:
    """Observation update with per-reference scores (see `state_likelihood`), evaluated at
    the state distances or, with `params.observe_with_pending`, at those plus the pending
    travel."""
    lik = state_likelihood(state_positions_m(belief, params), ref_distances_m, ref_scores, params)
    post = belief.p * lik
    offset, p = _recentre(belief.offset, post, belief.size, belief.n_states)
    return Belief(offset, p, belief.spacing_m, belief.n_states, belief.pending_m)
