"""The Matsumoto et al. baseline: localise to the single nearest reference.

Matsumoto et al. (1996-2000, "View-Sequenced Route Representation"), as the paper describes
it (Section IV-B, IV-E): the current image is compared with the current nearest reference
and the next one; if the next one matches better the robot relocalises to it, and the
relative orientation comes from the single current reference only. In Retrace the
orientation still runs through the same Kalman filter with u = 0 (reference A only), so a
comparison isolates the reference geometry (ours: Matsumoto's robot had no such filter).
"""

from __future__ import annotations

import math


def relocalise(index: int, score_here: float, score_next: float, n_references: int) -> int:
    """Index of the nearest reference after one comparison: advance when next is better.

    NaN scores count as "no match" (never better).
    """
    if not 0 <= index < n_references:
        raise ValueError(f"reference index {index} outside 0..{n_references - 1}")
    if index + 1 >= n_references:
        return index
    here = score_here if math.isfinite(score_here) else -math.inf
    nxt = score_next if math.isfinite(score_next) else -math.inf
    return index + 1 if nxt > here else index
