"""Ground-truth errors pooled over runs (the eval's tables).

The per-run geometry (waypoints, projection on the taught path, lateral and along-route
error) is the services' own, `server.services.ground_truth`, so that a live run's metrics and
the eval's are computed once, by `server.services.metrics.run_errors`.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike

from server.services.ground_truth import Stats, stats


def pooled(groups: Iterable[ArrayLike]) -> Stats:
    """`stats` over the concatenation of several runs' errors."""
    arrays = [np.asarray(g, dtype=np.float64).ravel() for g in groups]
    return stats(np.concatenate(arrays) if arrays else np.empty(0))
