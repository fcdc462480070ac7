"""Reference selection from a teaching log (paper Section IV-E, IV-F).

A new reference is taken once odometry says the robot has moved `max_separation_m` or
turned `max_rotation_deg` since the previous reference (the first and the last frame are
always references). A reference is labelled a *sharp turn* when the taught heading changes
faster than `sharp_turn_deg_per_m` over +/- `curvature_window_m` of travel around it (the
paper labels sharp turns "if a curvature threshold is exceeded" without giving one).

Along-route distance is the cumulative travel of the robot centre, |d(left + right) / 2|,
so it never decreases (ours: a reversing teacher still gets a monotonic route axis).
Selection is a pure function of the log and the parameters: re-run it with other values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.errors import InvalidRoute
from core.params import SelectionParams


@dataclass(frozen=True, slots=True, eq=False)
class TeachingLog:
    """Frames and odometry recorded while the operator drove the route.

    Attributes
    ----------
    panoramas : (N, H, W) uint8 grey panoramas (already unwarped).
    poses : (N, 3) float64 odometry pose x_m, y_m, theta_rad (wrapped or not: consumers
        unwrap it).
    wheels : (N, 2) float64 cumulative left / right wheel distance (m).
    stamps : (N,) float64 time stamps (s), non-decreasing.
    """

    panoramas: NDArray[np.uint8]
    poses: NDArray[np.float64]
    wheels: NDArray[np.float64]
    stamps: NDArray[np.float64]

    def __post_init__(self) -> None:
        p = self.panoramas
        if not isinstance(p, np.ndarray) or p.dtype != np.uint8 or p.ndim != 3:
            raise ValueError(
                "panoramas must be an (N, H, W) uint8 array, got "
                + (f"{p.dtype} {p.shape}" if isinstance(p, np.ndarray) else type(p).__name__)
            )
        n = p.shape[0]
        for name, arr, shape in (
            ("poses", self.poses, (n, 3)),
            ("wheels", self.wheels, (n, 2)),
            ("stamps", self.stamps, (n,)),
        ):
            if not isinstance(arr, np.ndarray) or arr.shape != shape:
                got = arr.shape if isinstance(arr, np.ndarray) else type(arr).__name__
                raise ValueError(f"{name} must have shape {shape}, got {got}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} contains NaN or inf")
        if n < 2:
            raise InvalidRoute(f"a teaching log needs at least 2 frames, got {n}")

    @property
    def n_frames(self) -> int:
        return int(self.panoramas.shape[0])

    def distances_m(self) -> NDArray[np.float64]:
        """(N,) along-route distance of each frame: cumulative |centre travel| (m)."""
        centre = 0.5 * (self.wheels[:, 0] + self.wheels[:, 1])
        d = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(centre)))])
        return d


@dataclass(frozen=True, slots=True, eq=False)
class ReferenceSelection:
    """Which log frames became references.

    Attributes
    ----------
    indices : (M,) increasing log indices of the references (first and last included).
    sharp_turn : (M,) bool, reference lies in a sharp turn.
    distances_m : (M,) along-route distance of each reference (m), non-decreasing.
    """

    indices: NDArray[np.intp]
    sharp_turn: NDArray[np.bool_]
    distances_m: NDArray[np.float64]

    @property
    def count(self) -> int:
        return int(self.indices.shape[0])


def heading_rate_deg_per_m(
    distances_m: NDArray[np.float64], theta_rad: NDArray[np.float64], window_m: float
) -> NDArray[np.float64]:
    """|heading change| per metre over +/- window_m around each sample (deg/m).

    Uses the heading interpolated at d - window and d + window (clamped to the log).
    """
    d = distances_m
    lo = np.clip(d - window_m, d[0], d[-1])
    hi = np.clip(d + window_m, d[0], d[-1])
    # np.interp needs increasing x: make ties strictly increasing by a tiny epsilon
    dx = d + np.arange(d.shape[0]) * 1e-12
    th_lo = np.interp(lo, dx, theta_rad)
    th_hi = np.interp(hi, dx, theta_rad)
    span = np.maximum(hi - lo, 1e-9)
    rate: NDArray[np.float64] = np.degrees(np.abs(th_hi - th_lo)) / span
    # a turn on the spot (no travel, heading change) is as sharp as it gets
    rate[(hi - lo) < 1e-6] = np.inf
    return rate


def select_references(log: TeachingLog, params: SelectionParams) -> ReferenceSelection:
    """Choose reference frames from a teaching log (max separation, max rotation).

    Raises
    ------
    InvalidRoute : fewer than 2 references result (e.g. the robot never moved or turned).
    """
    d = log.distances_m()
    theta = np.unwrap(log.poses[:, 2])  # tolerate headings wrapped to (-pi, pi]
    max_sep = params.max_separation_m
    max_rot = math.radians(params.max_rotation_deg)
    chosen = [0]
    last_d, last_th = d[0], theta[0]
    n = log.n_frames
    for i in range(1, n):
        if d[i] - last_d >= max_sep - 1e-12 or abs(theta[i] - last_th) >= max_rot - 1e-12:
            chosen.append(i)
            last_d, last_th = d[i], theta[i]
    return finish_selection(chosen, d, theta, params)


def finish_selection(
    chosen: list[int],
    distances_m: NDArray[np.float64],
    theta_rad: NDArray[np.float64],
    params: SelectionParams,
) -> ReferenceSelection:
    """The selection of log frames `chosen` (increasing, the first frame first) with the
    last frame added when the robot moved or turned after the last chosen one, and the
    sharp turns labelled by curvature. `InvalidRoute` when fewer than 2 result."""
    d, theta = distances_m, theta_rad
    n, last = d.shape[0], chosen[-1]
    if last != n - 1 and (d[n - 1] > d[last] or theta[n - 1] != theta[last]):
        chosen = [*chosen, n - 1]
    if len(chosen) < 2:
        raise InvalidRoute(
            "the teaching log yields fewer than 2 references: the robot did not move"
        )
    idx = np.asarray(chosen, dtype=np.intp)
    rate = heading_rate_deg_per_m(d, theta, params.curvature_window_m)
    sharp = rate[idx] > params.sharp_turn_deg_per_m
    return ReferenceSelection(indices=idx, sharp_turn=sharp, distances_m=d[idx].copy())
