"""Polyline simplification for display: the live view's taught trail (issue 19).

A taught route keeps one pose per camera frame (~5 cm apart: 200,000 points on a 10 km
route). Drawn as they are, every browser holding the live view receives and renders all of
them; `simplify` keeps the few that describe the same line to within a tolerance.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def _deviations(points: F64, a: int, b: int) -> F64:
    """Distance (m) of points a+1..b-1 from the segment a-b (from point a if a, b coincide)."""
    p = points[a + 1 : b]
    start, seg = points[a], points[b] - points[a]
    length2 = float(seg @ seg)
    if length2 == 0.0:
        out: F64 = np.hypot(*(p - start).T)
        return out
    t = np.clip((p - start) @ seg / length2, 0.0, 1.0)
    nearest = start + t[:, None] * seg
    dist: F64 = np.hypot(*(p - nearest).T)
    return dist


def simplify(points_xy: F64, tolerance_m: float) -> F64:
    """The vertices of `points_xy` (N, 2) that Ramer-Douglas-Peucker keeps: every dropped
    point lies within `tolerance_m` (m) of the simplified polyline's segment that spans it.
    The first and last points are always kept; the order is kept.

    Iterative (an explicit stack of spans), so a long route cannot exhaust the recursion
    limit; each span costs one vectorised distance computation.
    """
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points_xy must be (N, 2), got {pts.shape}")
    if not (np.isfinite(tolerance_m) and tolerance_m >= 0.0):
        raise ValueError(f"tolerance_m must be finite and >= 0, got {tolerance_m!r}")
    n = len(pts)
    if n <= 2:
        return pts.copy()
    keep = np.zeros(n, bool)
    keep[0] = keep[-1] = True
    spans = [(0, n - 1)]
    while spans:
        a, b = spans.pop()
        if b - a < 2:
            continue
        dev = _deviations(pts, a, b)
        i = int(np.argmax(dev))
        if dev[i] > tolerance_m:
            m = a + 1 + i
            keep[m] = True
            spans.append((a, m))
            spans.append((m, b))
    out: F64 = pts[keep]
    return out
