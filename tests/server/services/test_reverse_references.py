"""The references of a reverse run, read from the route database
(`server.services.references.load_route(direction="reverse")`,
`server.store.reverse_references.ReverseReferences`)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from core.params import NavParams
from core.reverse import reverse_strips, reversed_route
from server.services.errors import InvalidRequest
from server.services.references import load_route, select_and_store
from server.store import RecordNotFound, RouteStore, TeachFrame
from server.store.reverse_references import ReverseReferences


@pytest.fixture
def taught(tmp_path: Path) -> Iterator[tuple[RouteStore, int, int, np.ndarray]]:
    """A 20 m straight route of random 64 x 360 panoramas every 10 cm, its references
    selected with the defaults: (store, route id, set id, panoramas)."""
    rng = np.random.default_rng(5)
    n = 201
    panoramas = rng.integers(0, 256, (n, 64, 360), dtype=np.uint8)
    with RouteStore(tmp_path / "db.sqlite", synchronous="NORMAL") as store:
        rid = store.create_route("straight")
        store.add_teach_frames(
            rid,
            (
                TeachFrame(0.1 * i, 0.1 * i, 0.0, 0.0, 0.1 * i, 0.1 * i, panoramas[i])
                for i in range(n)
            ),
        )
        store.finish_route(rid)
        summary = select_and_store(store, rid, NavParams())
        yield store, rid, summary.reference_set_id, panoramas


def test_reverse_strips_are_the_teaching_frames_cut_half_a_turn_around(
    taught: tuple[RouteStore, int, int, np.ndarray],
) -> None:
    store, _, set_id, panoramas = taught
    seqs, _, _ = store.reference_table(set_id)
    forward = load_route(store, set_id, windowed=False)
    params = NavParams()
    front, rear = reverse_strips(panoramas[seqs], params.image, forward.rear_fov_deg)
    assert rear is not None
    for windowed in (True, False):
        reverse = load_route(store, set_id, windowed=windowed, direction="reverse")
        assert isinstance(reverse.references, ReverseReferences) == windowed
        assert np.array_equal(reverse.strips, front[::-1])
        assert reverse.rear_strips is not None
        assert np.array_equal(reverse.rear_strips, rear[::-1])
        # the geometry is the forward route's read backwards
        expected = reversed_route(forward, reverse.references)
        assert np.array_equal(reverse.distances_m, expected.distances_m)
        assert np.array_equal(reverse.poses, expected.poses)
        assert np.array_equal(reverse.profile_distance_m, expected.profile_distance_m)
    assert reverse.length_m == pytest.approx(forward.length_m)


def test_the_windowed_reverse_source_reads_ahead_the_way_the_run_goes(
    taught: tuple[RouteStore, int, int, np.ndarray],
) -> None:
    store, _, set_id, _ = taught
    reverse = load_route(store, set_id, direction="reverse")
    source = reverse.references
    assert isinstance(source, ReverseReferences)
    source.front(0, 3)
    source.drain()
    stats = source.stats()
    assert stats.misses == 1 and stats.prefetched == min(2, -(-source.n_references // 32) - 1)
    last = source.n_references - 1
    assert np.array_equal(source.front_at(np.array([0, last])), reverse.strips[[0, last]])
    source.close()


def test_a_bad_direction_is_refused(taught: tuple[RouteStore, int, int, np.ndarray]) -> None:
    store, _, set_id, _ = taught
    with pytest.raises(InvalidRequest, match="direction must be one of forward, reverse"):
        load_route(store, set_id, direction="sideways")  # type: ignore[arg-type]
    _, rid, _, _ = taught
    with pytest.raises(ValueError, match="no teaching frames asked for"):
        store.teach_images(rid, [])
    with pytest.raises(RecordNotFound, match="no teaching frames \\[9999\\]"):
        store.teach_images(rid, [3, 9999])
