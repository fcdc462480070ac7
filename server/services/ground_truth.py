"""Ground-truth geometry of a run: waypoints, lateral and along-route error (Table II).

Pure numpy. The taught path is the *true* trajectory of the teaching run (what the paper
marked on the ground); a repeat is the true trajectory of the autonomous run plus the
navigator's along-route estimate at each sample. `server.services.metrics.run_errors`
puts these together for one run; `server.eval.metrics` pools runs.

Measurement (deviation from the paper, which stopped the robot at each waypoint and measured
with a tape): the robot is not stopped. When the robot's true position passes the waypoint
(its projection on the taught path crosses the waypoint's along-route distance), the lateral
error is its perpendicular offset from the taught path, and the along-route error is the
navigator's estimate of its along-route distance minus the waypoint's. Stopping would change
the robot dynamics, which is why the paper put no waypoints in turns; we keep that rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Stats:
    """max / mean / standard deviation (population, ddof = 0) of absolute errors.

    Units are whatever the values were in (the report uses cm). Empty input gives ``n = 0``
    and NaN statistics.
    """

    max: float
    avg: float
    std: float
    n: int

    def to_json(self) -> dict[str, float | None]:
        """``{"max", "avg", "std"}`` rounded to 0.01, ``None`` when there is no sample."""

        def clean(value: float) -> float | None:
            return None if not math.isfinite(value) else round(value, 2)

        return {"max": clean(self.max), "avg": clean(self.avg), "std": clean(self.std)}


def stats(values: ArrayLike) -> Stats:
    """`Stats` of ``|values|``, ignoring NaN."""
    data = np.abs(np.asarray(values, dtype=np.float64).ravel())
    data = data[np.isfinite(data)]
    if data.size == 0:
        return Stats(math.nan, math.nan, math.nan, 0)
    return Stats(float(data.max()), float(data.mean()), float(data.std()), int(data.size))


def _as_path(path: ArrayLike) -> FloatArray:
    xy = np.asarray(path, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 2:
        raise ValueError(f"path must be (N >= 2, 2) metres, got shape {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise ValueError("path contains non-finite values")
    return xy


def distinct_mask(path: ArrayLike, min_step_m: float = 1e-3) -> NDArray[np.bool_]:
    """(N,) mask keeping the first point and each point >= `min_step_m` from the last kept."""
    xy = _as_path(path)
    keep = np.zeros(len(xy), dtype=bool)
    keep[0] = True
    last = xy[0]
    for i in range(1, len(xy)):
        if math.hypot(xy[i, 0] - last[0], xy[i, 1] - last[1]) >= min_step_m:
            keep[i] = True
            last = xy[i]
    return keep


def dedupe(path: ArrayLike, min_step_m: float = 1e-3) -> FloatArray:
    """Drop consecutive points closer than `min_step_m` (a stationary robot repeats poses)."""
    xy = _as_path(path)
    keep = distinct_mask(xy, min_step_m)
    if keep.sum() < 2:
        raise ValueError("path has fewer than two distinct points")
    return xy[keep]


def arclength(path: ArrayLike) -> FloatArray:
    """Cumulative distance along a polyline, ``(N,)`` metres starting at 0."""
    xy = _as_path(path)
    steps = np.hypot(*np.diff(xy, axis=0).T)
    return np.concatenate([[0.0], np.cumsum(steps)])


def point_at(path: ArrayLike, s_m: ArrayLike) -> FloatArray:
    """Positions at along-path distances `s_m` (clamped to the ends), ``(..., 2)``."""
    xy = _as_path(path)
    s_cum = arclength(xy)
    s = np.clip(np.asarray(s_m, dtype=np.float64), 0.0, s_cum[-1])
    return np.stack([np.interp(s, s_cum, xy[:, 0]), np.interp(s, s_cum, xy[:, 1])], axis=-1)


def heading_at(path: ArrayLike, s_m: ArrayLike, half_window_m: float = 0.5) -> FloatArray:
    """Path direction (rad, CCW from +x) at `s_m`, from the chord over ±`half_window_m`."""
    s = np.asarray(s_m, dtype=np.float64)
    ahead = point_at(path, s + half_window_m)
    behind = point_at(path, s - half_window_m)
    d = ahead - behind
    return np.arctan2(d[..., 1], d[..., 0])


def direction_change(path: ArrayLike, s_m: ArrayLike, half_window_m: float) -> FloatArray:
    """|Change of path direction| (rad, 0..pi) across [s - `half_window_m`,
    s + `half_window_m`] at each `s_m`: between the chords (±0.25 m) at either end."""
    s = np.asarray(s_m, dtype=np.float64)
    before = heading_at(path, s - half_window_m, 0.25)
    after = heading_at(path, s + half_window_m, 0.25)
    change: FloatArray = np.abs(np.angle(np.exp(1j * (after - before))))
    return change


def waypoint_distances(
    path: ArrayLike,
    spacing_m: float,
    *,
    turn_half_window_m: float = 2.0,
    max_turn_deg: float = 20.0,
    end_margin_m: float = 1.0,
) -> FloatArray:
    """Along-path distances of ground-truth waypoints: every `spacing_m`, none in turns.

    A candidate at distance s is dropped when the path direction changes by more than
    `max_turn_deg` between s − `turn_half_window_m` and s + `turn_half_window_m` (the paper:
    "no waypoints were allocated in the middle of turns"). The start is not a waypoint.
    """
    if not spacing_m > 0:
        raise ValueError(f"spacing_m must be > 0, got {spacing_m}")
    xy = _as_path(path)
    length = float(arclength(xy)[-1])
    candidates = np.arange(spacing_m, length - end_margin_m + 1e-9, spacing_m)
    if candidates.size == 0:
        return candidates
    turn = direction_change(xy, candidates, turn_half_window_m)
    straight: NDArray[np.float64] = candidates[turn <= math.radians(max_turn_deg)]
    return straight


@dataclass(frozen=True, slots=True)
class Profile:
    """A trajectory projected on the taught path.

    Attributes
    ----------
    s_m : (M,) float
        Along-path distance of each trajectory sample's nearest path point.
    lateral_m : (M,) float
        Signed perpendicular offset (m), positive to the LEFT of the path direction.
    """

    s_m: FloatArray
    lateral_m: FloatArray


def project(
    path: ArrayLike,
    points: ArrayLike,
    *,
    back_m: float = 5.0,
    ahead_m: float = 10.0,
    start_s_m: float = 0.0,
) -> Profile:
    """Project trajectory `points` (M, 2) onto `path`, following the trajectory in order.

    Each sample searches only the path segments within [s_prev − `back_m`, s_prev +
    `ahead_m`] of the previous sample's projection, so a route passing near itself is not
    confused (the robot starts at `start_s_m`). If no segment is in the window (the robot
    ran far away), the whole path is searched.
    """
    xy = _as_path(path)
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be (M, 2), got shape {pts.shape}")
    s_cum = arclength(xy)
    a = xy[:-1]
    seg = np.diff(xy, axis=0)
    seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-18)
    s_out = np.empty(len(pts))
    lat_out = np.empty(len(pts))
    s_prev = start_s_m
    for i, q in enumerate(pts):
        lo = int(np.searchsorted(s_cum, s_prev - back_m, side="right")) - 1
        hi = int(np.searchsorted(s_cum, s_prev + ahead_m, side="left")) + 1
        lo, hi = max(lo, 0), min(hi, len(seg))
        if hi <= lo:
            lo, hi = 0, len(seg)
        d = q - a[lo:hi]
        t = np.clip(np.einsum("ij,ij->i", d, seg[lo:hi]) / seg_len2[lo:hi], 0.0, 1.0)
        foot = a[lo:hi] + t[:, None] * seg[lo:hi]
        dist2 = np.einsum("ij,ij->i", q - foot, q - foot)
        j = int(np.argmin(dist2))
        k = lo + j
        cross = seg[k, 0] * (q[1] - a[k, 1]) - seg[k, 1] * (q[0] - a[k, 0])
        s_out[i] = s_cum[k] + t[j] * math.sqrt(seg_len2[k])
        lat_out[i] = math.copysign(math.sqrt(dist2[j]), cross) if cross != 0 else 0.0
        s_prev = s_out[i]
    return Profile(s_out, lat_out)


@dataclass(frozen=True, slots=True)
class WaypointErrors:
    """Errors at each waypoint (NaN where the robot never reached it).

    Attributes
    ----------
    s_m : (K,) float
        Waypoint along-path distances (true arclength of the taught path).
    lateral_m : (K,) float
        Signed lateral offset when passing the waypoint (positive left).
    along_m : (K,) float
        Navigator's along-route estimate minus the true along-path distance (positive:
        the navigator believes it is further along than it is); NaN without estimates.
    """

    s_m: FloatArray
    lateral_m: FloatArray
    along_m: FloatArray

    @property
    def reached(self) -> NDArray[np.bool_]:
        return np.isfinite(self.lateral_m)

    def lateral_stats_cm(self) -> Stats:
        return stats(self.lateral_m * 100.0)

    def along_stats_cm(self) -> Stats:
        return stats(self.along_m * 100.0)


def waypoint_errors(
    profile: Profile,
    waypoints_s_m: ArrayLike,
    estimate_s_m: ArrayLike | None = None,
    *,
    max_lateral_m: float = 5.0,
) -> WaypointErrors:
    """Errors when the trajectory first passes each waypoint.

    Parameters
    ----------
    profile : Profile
        The repeat trajectory projected on the taught path (`project`).
    waypoints_s_m : (K,) float
        Waypoint distances along the taught path (`waypoint_distances`).
    estimate_s_m : (M,) float, optional
        The navigator's along-route estimate at each trajectory sample, already expressed
        in taught-path arclength (see `odometric_to_path_s`).
    max_lateral_m : float
        A crossing farther than this from the path does not count (the robot is lost).
    """
    wp = np.asarray(waypoints_s_m, dtype=np.float64).ravel()
    s = profile.s_m
    lat = profile.lateral_m
    est = None if estimate_s_m is None else np.asarray(estimate_s_m, dtype=np.float64).ravel()
    if est is not None and est.shape != s.shape:
        raise ValueError(f"estimate_s_m has shape {est.shape}, trajectory {s.shape}")
    lateral = np.full(wp.shape, np.nan)
    along = np.full(wp.shape, np.nan)
    cursor = 0
    for k, target in enumerate(wp):
        hits = np.nonzero((s[cursor:-1] < target) & (s[cursor + 1 :] >= target))[0]
        if hits.size == 0:
            # The start sample may already be past a waypoint only if the run starts later.
            continue
        i = cursor + int(hits[0])
        frac = (target - s[i]) / max(s[i + 1] - s[i], 1e-12)
        value = lat[i] + frac * (lat[i + 1] - lat[i])
        if abs(value) > max_lateral_m:
            continue
        lateral[k] = value
        if est is not None:
            along[k] = est[i] + frac * (est[i + 1] - est[i]) - target
        cursor = i
    return WaypointErrors(wp, lateral, along)


def odometric_to_path_s(
    teach_odometric_s_m: ArrayLike, teach_path_s_m: ArrayLike, values_m: ArrayLike
) -> FloatArray:
    """Map route distances measured by teaching odometry onto true taught-path arclength.

    The navigator localises in the route's own (odometric) distance; the teaching run's
    samples give both its odometric distance and its true arclength, so interpolating
    between them converts an estimate into the taught path's metric (linear extrapolation
    beyond the ends).
    """
    odo = np.asarray(teach_odometric_s_m, dtype=np.float64).ravel()
    true = np.asarray(teach_path_s_m, dtype=np.float64).ravel()
    if odo.shape != true.shape or odo.size < 2:
        raise ValueError("teaching samples must be two equal-length arrays of >= 2 values")
    order = np.argsort(odo, kind="stable")
    odo, true = np.maximum.accumulate(odo[order]), true[order]
    v = np.asarray(values_m, dtype=np.float64)
    out = np.interp(v, odo, true)
    span = odo[-1] - odo[0]
    if span > 0:
        ratio = (true[-1] - true[0]) / span
        out = np.where(v > odo[-1], true[-1] + (v - odo[-1]) * ratio, out)
        out = np.where(v < odo[0], true[0] + (v - odo[0]) * ratio, out)
    return out
