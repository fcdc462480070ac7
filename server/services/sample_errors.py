"""Lateral error over every control step and at turn exits: what a user sees (issue #17).

The paper's waypoints (`server.services.ground_truth.waypoint_distances`) lie every 10 m and
never in turns, so a corner's exit (where the robot is worst) is 9-11 m from the nearest
waypoint on the campus routes. These figures cover what the waypoints miss:

- ``lateral_all``: |lateral offset| from the taught path at every step of the run (max, avg,
  95th percentile). A run that starts off the path (more than `OFF_PATH_START_M` from it)
  is still converging at first, so its first `START_SKIP_M` of progress are left out, and
  the figures say so (``skipped_start_m``).
- ``turn_exit``: the max |lateral offset| over the `TURN_EXIT_M` after the end of each sharp
  turn of the taught path (direction change over `SHARP_TURN_DEG` across a
  2 x `TURN_HALF_WINDOW_M` window).

Pure functions of the taught path and the run's projection on it (`ground_truth.Profile`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from server.services.ground_truth import Profile, arclength, direction_change

FloatArray = NDArray[np.float64]

#: A run whose first step is farther than this from the taught path starts "off the path" (m).
OFF_PATH_START_M = 0.05
#: Progress left out of `lateral_all` for a run that starts off the path (m).
START_SKIP_M = 5.0
#: A sharp turn: the path direction changes by more than this across the window (deg).
SHARP_TURN_DEG = 45.0
#: Half the window the direction change is measured over (m), as for the waypoints.
TURN_HALF_WINDOW_M = 2.0
#: Length of path after each sharp turn's end that counts as its exit (m).
TURN_EXIT_M = 10.0
_SCAN_STEP_M = 0.1


def sharp_turn_ends(
    path: ArrayLike,
    *,
    min_turn_deg: float = SHARP_TURN_DEG,
    half_window_m: float = TURN_HALF_WINDOW_M,
) -> FloatArray:
    """Along-path distance (m) where each sharp turn of `path` (N, 2) ends, in order.

    The path is scanned every 0.1 m; at s the direction change is measured between the chords
    at s - `half_window_m` and s + `half_window_m` (each over ±0.25 m). A turn is a run of
    scan points over `min_turn_deg`; it ends `half_window_m` before the last of them: at the
    corner itself for a sharp corner, half-way round a rounded one (so the exit counts the
    turn's second half too). Only points whose window lies inside the path are scanned.
    """
    xy = np.asarray(path, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 2:
        raise ValueError(f"path must be (N >= 2, 2) metres, got shape {xy.shape}")
    length = float(arclength(xy)[-1])
    margin = half_window_m + 0.25  # both chords inside the path
    s = np.arange(margin, length - margin + 1e-9, _SCAN_STEP_M)
    if s.size == 0:
        return np.empty(0)
    turning = direction_change(xy, s, half_window_m) > math.radians(min_turn_deg)
    last = np.flatnonzero(turning & ~np.append(turning[1:], False))  # last point of each turn
    ends: FloatArray = np.clip(s[last] - half_window_m, 0.0, length)
    return ends


@dataclass(frozen=True, slots=True)
class SampleErrors:
    """A run's lateral error over every step and at turn exits (cm).

    Attributes
    ----------
    max_cm, avg_cm, p95_cm:
        |lateral| over the steps counted (NaN when none is).
    steps:
        Steps counted.
    skipped_start_m:
        Progress left out at the start (0, or `START_SKIP_M` for a run that started off the
        path).
    turn_exit_max_cm:
        Max |lateral| over the exits of the sharp turns the run passed (NaN when it passed
        none).
    turns:
        Sharp turns of the taught path.
    """

    max_cm: float
    avg_cm: float
    p95_cm: float
    steps: int
    skipped_start_m: float
    turn_exit_max_cm: float
    turns: int

    def to_json(self) -> dict[str, dict[str, float | int | None]]:
        """``{"lateral_all_cm": {"max", "avg", "p95", "steps", "skipped_start_m"},
        "turn_exit_cm": {"max", "turns"}}`` (cm rounded to 0.01, None for NaN)."""
        return {
            "lateral_all_cm": {
                "max": _cm(self.max_cm),
                "avg": _cm(self.avg_cm),
                "p95": _cm(self.p95_cm),
                "steps": self.steps,
                "skipped_start_m": self.skipped_start_m,
            },
            "turn_exit_cm": {"max": _cm(self.turn_exit_max_cm), "turns": self.turns},
        }


def sample_errors(taught_xy: ArrayLike, profile: Profile) -> SampleErrors:
    """`SampleErrors` of a run projected on its taught path (`ground_truth.project`)."""
    s = np.asarray(profile.s_m, dtype=np.float64)
    lateral = np.abs(np.asarray(profile.lateral_m, dtype=np.float64))
    if s.size == 0:
        raise ValueError("the run has no steps")
    skipped = 0.0
    counted = np.ones(s.size, dtype=bool)
    if lateral[0] > OFF_PATH_START_M:
        skipped = START_SKIP_M
        reached = np.flatnonzero(s >= s[0] + START_SKIP_M)
        counted[: reached[0] if reached.size else s.size] = False
    kept = lateral[counted] * 100.0
    ends = sharp_turn_ends(taught_xy)
    in_exit = np.zeros(s.size, dtype=bool)
    for end in ends:
        in_exit |= (s > end) & (s <= end + TURN_EXIT_M)
    exits = lateral[in_exit] * 100.0
    max_cm, avg_cm, p95_cm = lateral_figures(kept)
    return SampleErrors(
        max_cm=max_cm,
        avg_cm=avg_cm,
        p95_cm=p95_cm,
        steps=int(kept.size),
        skipped_start_m=skipped,
        turn_exit_max_cm=float(exits.max()) if exits.size else math.nan,
        turns=int(ends.size),
    )


def lateral_figures(lateral_cm: ArrayLike) -> tuple[float, float, float]:
    """(max, avg, 95th percentile) of |`lateral_cm`| (NaN each when it is empty)."""
    a = np.abs(np.asarray(lateral_cm, dtype=np.float64)).ravel()
    if not a.size:
        return math.nan, math.nan, math.nan
    return float(a.max()), float(a.mean()), float(np.percentile(a, 95))


def _cm(value: float) -> float | None:
    return round(value, 2) if math.isfinite(value) else None
