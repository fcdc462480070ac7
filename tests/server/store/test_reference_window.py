"""Reading a reference set by window: range reads, batched writes and the windowed source
(`server.store.references.StoreReferences`: LRU bound, prefetch hits and misses)."""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from server.store import RecordNotFound, ReferenceEntry, RouteStore, TeachFrame
from server.store.references import StoreReferences

H, WF, WR = 6, 10, 4  # strip height, front and rear widths (px)


def strips(n: int, seed: int = 3) -> np.ndarray:
    """(n, H, WF + WR) random stored strips (front | rear)."""
    return np.random.default_rng(seed).integers(0, 256, (n, H, WF + WR), dtype=np.uint8)


def store_set(store: RouteStore, images: np.ndarray, codec: str = "png") -> int:
    """A route with one teaching frame per reference and a set of `images`; its id."""
    n = images.shape[0]
    rid = store.create_route("window")
    frames = (
        TeachFrame(0.1 * i, 0.35 * i, 0.0, 0.0, 0.35 * i, 0.35 * i, np.zeros((1, 1), np.uint8))
        for i in range(n)
    )
    assert store.add_teach_frames(rid, frames, batch=7) == n
    store.finish_route(rid)
    entries = [ReferenceEntry(i, 0.35 * i, False) for i in range(n)]

    def lazily() -> Iterator[np.ndarray]:  # a generator: the store must not need a list
        yield from images

    rec = store.add_reference_set(
        rid, {"note": "test"}, entries, lazily(), length_m=0.35 * (n - 1), codec=codec, batch=5
    )
    return rec.id


@pytest.fixture
def store(tmp_path: Path) -> Iterator[RouteStore]:
    with RouteStore(tmp_path / "db.sqlite", synchronous="NORMAL") as s:
        yield s


def test_range_reads_return_exactly_the_written_strips(store: RouteStore) -> None:
    images = strips(23)
    set_id = store_set(store, images)
    np.testing.assert_array_equal(store.reference_images(set_id), images)
    for lo, hi in ((0, 1), (0, 23), (5, 12), (22, 23)):
        np.testing.assert_array_equal(store.reference_images(set_id, lo, hi), images[lo:hi])
    at = [0, 3, 4, 17, 22]
    np.testing.assert_array_equal(store.reference_images_at(set_id, at), images[at])
    with pytest.raises(RecordNotFound, match=r"no references 20\.\.23"):
        store.reference_images(set_id, 20, 24)
    with pytest.raises(ValueError, match="increasing"):
        store.reference_images_at(set_id, [3, 3])
    rec = store.reference_set(set_id)
    assert rec.count == 23 and rec.bytes > 0
    assert [e.frame_seq for e in rec.entries] == list(range(23))


def test_a_set_with_fewer_images_than_entries_is_not_stored(store: RouteStore) -> None:
    rid = store.create_route("short")
    entries = [ReferenceEntry(i, float(i), False) for i in range(3)]
    with pytest.raises(ValueError, match="3 entries but 2 images"):
        store.add_reference_set(rid, {}, entries, iter(strips(2)), length_m=2.0)
    assert store.latest_reference_set(rid) is None


def test_batched_teaching_frames_equal_frames_added_one_by_one(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    frames = [
        TeachFrame(0.1 * i, 0.05 * i, 0.01 * i * i, 0.02 * i, 0.05 * i, 0.051 * i,
                   rng.integers(0, 256, (4, 8), dtype=np.uint8))
        for i in range(11)
    ]
    with RouteStore(tmp_path / "a.sqlite") as a, RouteStore(tmp_path / "b.sqlite") as b:
        ra, rb = a.create_route("one by one"), b.create_route("batched")
        for f in frames:
            a.add_teach_frame(ra, f)
        assert b.add_teach_frames(rb, frames[:4], batch=3) == 4
        assert b.add_teach_frames(rb, frames[4:], batch=3) == 7  # appends after the first
        fa, fb = a.teach_frames(ra), b.teach_frames(rb)
        assert a.route(ra).frames == b.route(rb).frames == 11
        assert math.isclose(a.route(ra).length_m, b.route(rb).length_m, rel_tol=1e-12)
        for name in ("seq", "stamps_s", "poses", "wheels", "panoramas"):
            np.testing.assert_array_equal(getattr(fa, name), getattr(fb, name))
        streamed = list(b.iter_teach_images(rb, batch=4))
        assert [s for s, _ in streamed] == list(range(11))
        np.testing.assert_array_equal(np.stack([p for _, p in streamed]), fb.panoramas)


def _source(store: RouteStore, set_id: int, n: int, **kw: int) -> StoreReferences:
    return StoreReferences(
        store, set_id, n_references=n, height=H, front_width=WF, rear_width=WR, **kw
    )


def test_the_cache_never_holds_more_than_its_capacity(store: RouteStore) -> None:
    n = 50
    images = strips(n)
    src = _source(store, store_set(store, images), n, block=4, capacity=3, ahead=1)
    rng = np.random.default_rng(1)
    for _ in range(60):
        lo = int(rng.integers(0, n))
        hi = int(rng.integers(lo, min(lo + 9, n) + 1))
        np.testing.assert_array_equal(src.front(lo, hi), images[lo:hi, :, :WF])
        np.testing.assert_array_equal(src.rear(lo, hi), images[lo:hi, :, WF:])
        assert src.stats().cached_blocks <= 3
        src.drain()
        assert src.stats().cached_blocks <= 3
    stats = src.stats()
    assert stats.evicted > 0 and stats.hits > 0
    np.testing.assert_array_equal(src.front_at(np.array([1, 30, 49])), images[[1, 30, 49], :, :WF])
    assert src.stats().scanned == 3 and src.stats().cached_blocks <= 3
    with pytest.raises(ValueError, match="outside"):
        src.front(48, 51)
    src.close()


def test_prefetch_turns_a_walk_along_the_route_into_hits(store: RouteStore) -> None:
    n, block = 40, 4
    images = strips(n)
    set_id = store_set(store, images)
    ahead = _source(store, set_id, n, block=block, capacity=4, ahead=2)
    for i in range(n):  # one reference at a time, as the navigator's bank asks
        np.testing.assert_array_equal(ahead.front(i, i + 1)[0], images[i, :, :WF])
        ahead.drain()  # the robot takes longer per block than the prefetch thread
    s = ahead.stats()
    assert (s.misses, s.waits, s.prefetched) == (1, 0, n // block - 1)
    assert s.hits == n - 1 and s.prefetch_errors == 0
    ahead.close()
    without = _source(store, set_id, n, block=block, capacity=4, ahead=0)
    for i in range(n):
        without.front(i, i + 1)
    s = without.stats()
    assert (s.misses, s.prefetched, s.hits) == (n // block, 0, n - n // block)


class _SlowStore(RouteStore):
    """Range reads of references >= `slow_from` wait for `release` (a slow disk)."""

    slow_from = 1 << 30
    release = threading.Event()

    def reference_images(self, set_id: int, lo: int = 0, hi: int | None = None) -> np.ndarray:
        if lo >= self.slow_from:
            assert self.release.wait(5.0)
        return super().reference_images(set_id, lo, hi)


def test_a_block_still_being_prefetched_is_waited_for_and_counted(tmp_path: Path) -> None:
    with _SlowStore(tmp_path / "slow.sqlite", synchronous="NORMAL") as store:
        images = strips(16)
        set_id = store_set(store, images)
        store.slow_from = 8
        store.release = threading.Event()
        src = _source(store, set_id, 16, block=8, capacity=3, ahead=1)
        src.front(0, 1)  # a miss; block 1 (references 8..15) now being prefetched
        threading.Timer(0.05, store.release.set).start()
        np.testing.assert_array_equal(src.front(8, 16), images[8:, :, :WF])
        s = src.stats()
        assert (s.misses, s.waits, s.prefetched) == (1, 1, 1)
        assert 40.0 <= s.max_stall_ms < 5000.0
        src.close()
