"""Where a route's reference strips come from: a `ReferenceSource`, read by index range.

A route keeps, per reference, a grey template strip and, with rear templates, a rear strip
(`core.route`). The source hands out the strips of references [lo, hi) on request, so what
a route holds in memory need not grow with its length:

* `ArraySource` holds every strip in memory: routes built in memory, tests, small replays
  (the behaviour before issue 19);
* the route database's windowed source (`server.store.references.StoreReferences`) reads
  them by window, keeps an LRU and reads ahead on a thread.

Pure here: the protocol and the in-memory source, no I/O.

Contract of a source: for an index it always returns the same pixels (callers may cache
anything derived from them, as `core.navigator` caches spectra), so a route gives the same
navigation results whatever its source; returned arrays must not be written to.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from core.errors import InvalidRoute


class ReferenceSource(Protocol):
    """The strips of a route's references (see the module docstring).

    Shapes: front strips are (H, Wf) uint8, rear strips (H, Wr) uint8 (px), the widths those
    of `core.route.strip_width`.
    """

    @property
    def n_references(self) -> int:
        """N, the number of references."""
        ...

    @property
    def front_shape(self) -> tuple[int, int]:
        """(H, Wf) of one front strip (px)."""
        ...

    @property
    def rear_shape(self) -> tuple[int, int] | None:
        """(H, Wr) of one rear strip (px), None when the route has no rear strips."""
        ...

    def front(self, lo: int, hi: int) -> NDArray[np.uint8]:
        """(hi - lo, H, Wf) front strips of references lo..hi-1."""
        ...

    def rear(self, lo: int, hi: int) -> NDArray[np.uint8]:
        """(hi - lo, H, Wr) rear strips of references lo..hi-1 (ValueError without them)."""
        ...

    def front_at(self, indices: NDArray[np.intp]) -> NDArray[np.uint8]:
        """(K, H, Wf) front strips of the increasing `indices` (K,): one pass over a part of
        the route (global localisation's scan), which a windowed source reads past its
        cache."""
        ...


def check_range(lo: int, hi: int, n: int) -> None:
    """ValueError unless 0 <= lo <= hi <= n."""
    if not 0 <= lo <= hi <= n:
        raise ValueError(f"reference range [{lo}, {hi}) is outside [0, {n})")


def check_indices(indices: NDArray[np.intp], n: int) -> NDArray[np.intp]:
    """`indices` as a 1-D intp array; ValueError unless increasing and inside [0, n)."""
    idx = np.asarray(indices, dtype=np.intp)
    if idx.ndim != 1:
        raise ValueError(f"indices must be 1-D, got shape {idx.shape}")
    if idx.size and (idx[0] < 0 or idx[-1] >= n or np.any(np.diff(idx) <= 0)):
        raise ValueError(f"indices must be increasing and inside [0, {n})")
    return idx


@dataclass(frozen=True, slots=True, eq=False)
class ArraySource:
    """Every strip in memory.

    Attributes
    ----------
    strips : (N, H, Wf) uint8 front strips.
    rear_strips : (N, H, Wr) uint8 rear strips, or None.
    """

    strips: NDArray[np.uint8]
    rear_strips: NDArray[np.uint8] | None = None

    def __post_init__(self) -> None:
        s = self.strips
        if not isinstance(s, np.ndarray) or s.dtype != np.uint8 or s.ndim != 3:
            raise InvalidRoute("route strips must be an (N, H, Ws) uint8 array")
        r = self.rear_strips
        if r is not None:
            if not isinstance(r, np.ndarray) or r.dtype != np.uint8 or r.ndim != 3:
                raise InvalidRoute("route rear strips must be an (N, H, Wr) uint8 array")
            if r.shape[:2] != s.shape[:2]:
                raise InvalidRoute(
                    f"rear strips must have shape {(*s.shape[:2], r.shape[2])}, got {r.shape}"
                )

    @property
    def n_references(self) -> int:
        return int(self.strips.shape[0])

    @property
    def front_shape(self) -> tuple[int, int]:
        return int(self.strips.shape[1]), int(self.strips.shape[2])

    @property
    def rear_shape(self) -> tuple[int, int] | None:
        r = self.rear_strips
        return None if r is None else (int(r.shape[1]), int(r.shape[2]))

    def front(self, lo: int, hi: int) -> NDArray[np.uint8]:
        check_range(lo, hi, self.n_references)
        return self.strips[lo:hi]

    def rear(self, lo: int, hi: int) -> NDArray[np.uint8]:
        if self.rear_strips is None:
            raise ValueError("the route has no rear strips")
        check_range(lo, hi, self.n_references)
        return self.rear_strips[lo:hi]

    def front_at(self, indices: NDArray[np.intp]) -> NDArray[np.uint8]:
        out: NDArray[np.uint8] = self.strips[check_indices(indices, self.n_references)]
        return out
