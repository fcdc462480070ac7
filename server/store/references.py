"""A route's reference strips read by window from the route database (issue 19).

`StoreReferences` is the windowed `core.references.ReferenceSource`: it reads the stored
strips of references in blocks of `block` consecutive references (one range read on the
primary key, `RouteStore.reference_images`), keeps the last `capacity` blocks used (an LRU)
and, whenever a block is used, reads the next `ahead` blocks on a prefetch thread, so the
control thread finds the references ahead of the robot already decoded. A block that is
not there yet when asked for is read at once on the caller's thread (a *miss*; or, when
the prefetch thread is reading it already, the caller waits for that read: a *wait*);
`stats` counts both, with the longest time a call spent on them. Memory: at most
`capacity` blocks (plus the ones being read), whatever the route's length.

A stored image is the front strip with the rear strip on its right
(`server.services.references`); `front` and `rear` split it at `front_width`. Decoding is
deterministic, so the strips are exactly those an in-memory route loaded from the same set
holds, and navigation results are identical.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.references import check_indices, check_range
from server.store.db import RouteStore, StoreError


@dataclass(frozen=True, slots=True)
class CacheStats:
    """What a `StoreReferences` did so far (counts of block look-ups unless said).

    Attributes
    ----------
    hits : blocks found in the cache.
    misses : blocks read at once on the caller's thread (not there, not being read).
    waits : blocks the caller waited for while the prefetch thread read them.
    prefetched : blocks read by the prefetch thread.
    evicted : blocks dropped from the cache (least recently used first).
    scanned : references read past the cache (`front_at`).
    cached_blocks : blocks in the cache now; `capacity` the most it holds.
    max_stall_ms : the longest a single block look-up kept its caller (miss or wait, ms).
    prefetch_errors : prefetch reads that failed (the block is then read at once).
    """

    hits: int
    misses: int
    waits: int
    prefetched: int
    evicted: int
    scanned: int
    cached_blocks: int
    capacity: int
    max_stall_ms: float
    prefetch_errors: int


@dataclass(frozen=True, slots=True, eq=False)
class _Block:
    """Decoded strips of references first..first+len-1: (k, H, Wf) and (k, H, Wr) uint8."""

    front: NDArray[np.uint8]
    rear: NDArray[np.uint8] | None


class StoreReferences:
    """The strips of reference set `set_id`, read by window (see the module docstring).

    Parameters
    ----------
    store : the route database.
    set_id : the reference set.
    n_references : N, the set's reference count.
    height : H of a strip (px).
    front_width, rear_width : Wf and Wr of a stored strip (px); rear_width 0 when the set
        has no rear strips.
    block : references per block (the unit of reading and caching).
    capacity : blocks the cache holds (>= ahead + 2: the block in use, the one behind).
    ahead : blocks read ahead of the last block used; 0 turns the prefetch thread off.
    """

    def __init__(
        self,
        store: RouteStore,
        set_id: int,
        *,
        n_references: int,
        height: int,
        front_width: int,
        rear_width: int = 0,
        block: int = 32,
        capacity: int = 8,
        ahead: int = 2,
    ) -> None:
        if block < 1 or ahead < 0 or capacity < ahead + 2:
            raise ValueError(
                f"need block >= 1, ahead >= 0, capacity >= ahead + 2; got block {block}, "
                f"ahead {ahead}, capacity {capacity}"
            )
        if n_references < 0 or height < 1 or front_width < 1 or rear_width < 0:
            raise ValueError("n_references, height and widths must be positive")
        self.store = store
        self.set_id = set_id
        self._n = n_references
        self._h = height
        self._wf = front_width
        self._wr = rear_width
        self.block = block
        self.capacity = capacity
        self.ahead = ahead
        self._lock = threading.Lock()
        self._cache: OrderedDict[int, _Block] = OrderedDict()
        self._inflight: dict[int, Future[_Block]] = {}
        self._executor: ThreadPoolExecutor | None = None
        self._closed = False
        self._hits = self._misses = self._waits = self._prefetched = 0
        self._evicted = self._scanned = self._prefetch_errors = 0
        self._max_stall_s = 0.0

    # ------------------------------------------------------------ ReferenceSource
    @property
    def n_references(self) -> int:
        return self._n

    @property
    def front_shape(self) -> tuple[int, int]:
        return self._h, self._wf

    @property
    def rear_shape(self) -> tuple[int, int] | None:
        return (self._h, self._wr) if self._wr > 0 else None

    def front(self, lo: int, hi: int) -> NDArray[np.uint8]:
        check_range(lo, hi, self._n)
        return self._gather(lo, hi, rear=False)

    def rear(self, lo: int, hi: int) -> NDArray[np.uint8]:
        if self._wr == 0:
            raise ValueError("the route has no rear strips")
        check_range(lo, hi, self._n)
        return self._gather(lo, hi, rear=True)

    def front_at(self, indices: NDArray[np.intp]) -> NDArray[np.uint8]:
        idx = check_indices(indices, self._n)
        if idx.size == 0:
            return np.zeros((0, self._h, self._wf), np.uint8)
        images = self._load_at(idx)
        self._check_shape(images)
        with self._lock:
            self._scanned += int(idx.size)
        return np.ascontiguousarray(images[:, :, : self._wf])

    # ------------------------------------------------------------------ lifecycle
    def stats(self) -> CacheStats:
        with self._lock:
            return CacheStats(
                hits=self._hits,
                misses=self._misses,
                waits=self._waits,
                prefetched=self._prefetched,
                evicted=self._evicted,
                scanned=self._scanned,
                cached_blocks=len(self._cache),
                capacity=self.capacity,
                max_stall_ms=self._max_stall_s * 1e3,
                prefetch_errors=self._prefetch_errors,
            )

    def drain(self, timeout_s: float = 5.0) -> None:
        """Wait until the prefetch thread has read what it was asked to (tests, benches)."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                pending = list(self._inflight.values())
            if not pending:
                return
            for fut in pending:
                fut.exception(timeout=max(deadline - time.monotonic(), 0.0))

    def close(self) -> None:
        """Stop prefetching (queued reads are dropped) and empty the cache. Reads after
        `close` still work, at once on the caller's thread."""
        with self._lock:
            self._closed = True
            executor, self._executor = self._executor, None
            self._cache.clear()
            self._inflight.clear()
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ internals
    def _gather(self, lo: int, hi: int, *, rear: bool) -> NDArray[np.uint8]:
        if lo == hi:
            width = self._wr if rear else self._wf
            return np.zeros((0, self._h, width), np.uint8)
        first, last = lo // self.block, (hi - 1) // self.block
        parts = []
        for b in range(first, last + 1):
            blk = self._get(b)
            arr = blk.rear if rear else blk.front
            assert arr is not None
            start = b * self.block
            parts.append(arr[max(lo - start, 0) : min(hi - start, arr.shape[0])])
        self._read_ahead(last)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def _get(self, b: int) -> _Block:
        with self._lock:
            blk = self._cache.get(b)
            if blk is not None:
                self._cache.move_to_end(b)
                self._hits += 1
                return blk
            fut = self._inflight.get(b)
        t0 = time.perf_counter()
        waited = False
        if fut is not None:
            try:
                blk = fut.result()
                waited = True
            except Exception:  # the prefetch failed: read it here, raising what it raises
                blk = self._read(b)
        else:
            blk = self._read(b)
        stall = time.perf_counter() - t0
        with self._lock:
            if waited:
                self._waits += 1
            else:
                self._misses += 1
            self._max_stall_s = max(self._max_stall_s, stall)
            self._put(b, blk)
        return blk

    def _read(self, b: int) -> _Block:
        lo = b * self.block
        hi = min(lo + self.block, self._n)
        images = self._load(lo, hi)
        self._check_shape(images)
        front = np.ascontiguousarray(images[:, :, : self._wf])
        rear = np.ascontiguousarray(images[:, :, self._wf :]) if self._wr > 0 else None
        for arr in (front, rear):
            if arr is not None:
                arr.flags.writeable = False
        return _Block(front, rear)

    def _load(self, lo: int, hi: int) -> NDArray[np.uint8]:
        """(hi - lo, H, Wf + Wr) stored images of references lo..hi-1 (front | rear)."""
        return self.store.reference_images(self.set_id, lo, hi)

    def _load_at(self, indices: NDArray[np.intp]) -> NDArray[np.uint8]:
        """(K, H, Wf + Wr) stored images of the increasing reference `indices`."""
        return self.store.reference_images_at(self.set_id, indices.tolist())

    def _check_shape(self, images: NDArray[np.uint8]) -> None:
        if images.shape[1:] != (self._h, self._wf + self._wr):
            raise StoreError(
                f"reference set {self.set_id}: stored strips are {images.shape[1:]}, "
                f"expected {(self._h, self._wf + self._wr)}"
            )

    def _put(self, b: int, blk: _Block) -> None:
        """Insert block `b` as the most recent one, evicting beyond `capacity` (lock held)."""
        if self._closed:
            return
        self._cache[b] = blk
        self._cache.move_to_end(b)
        while len(self._cache) > self.capacity:
            self._cache.popitem(last=False)
            self._evicted += 1

    def _read_ahead(self, last: int) -> None:
        if self.ahead == 0:
            return
        n_blocks = -(-self._n // self.block)
        with self._lock:
            if self._closed:
                return
            for b in range(last + 1, min(last + 1 + self.ahead, n_blocks)):
                if b in self._cache or b in self._inflight:
                    continue
                if self._executor is None:
                    self._executor = ThreadPoolExecutor(1, thread_name_prefix="refs-prefetch")
                self._inflight[b] = self._executor.submit(self._prefetch, b)

    def _prefetch(self, b: int) -> _Block:
        try:
            blk = self._read(b)
        except BaseException:
            with self._lock:
                self._prefetch_errors += 1
                self._inflight.pop(b, None)
            raise
        with self._lock:
            self._prefetched += 1
            self._put(b, blk)
            self._inflight.pop(b, None)
        return blk
