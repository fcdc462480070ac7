"""Experiences in the route database (issue 18): round trip, windowed reading, what goes with
a route, a reference set or a run's samples, and the version 3 -> 4 migration."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from server.store import (
    SCHEMA_VERSION,
    ExperienceEntry,
    RecordNotFound,
    ReferenceEntry,
    RouteStore,
)
from server.store.db import MIGRATIONS
from server.store.experience_references import ExperienceReferences
from tests.server.store.test_store import frame, panorama, run_sample

N = 5
FRONT, REAR = 30, 12


def strip(i: int) -> np.ndarray:
    return panorama(100 + i, (70, FRONT + REAR))


@pytest.fixture
def store(tmp_path: Path) -> RouteStore:
    s = RouteStore.open_in(tmp_path)
    route = s.create_route("r")
    for i in range(6):
        s.add_teach_frame(route, frame(i))
    s.finish_route(route)
    entries = [ReferenceEntry(i, 0.05 * i, False) for i in range(N)]
    s.add_reference_set(route, {}, entries, [panorama(i, (70, FRONT + REAR)) for i in range(N)],
                        length_m=0.2)
    run = s.create_run(route, 1, method="zk", params={})
    for i in range(3):
        s.add_run_sample(run, run_sample(i))
    s.finish_run(run, state="completed", stop_code=None, stop_reason=None)
    return s


def keep(store: RouteStore, run_id: int | None = 1) -> int:
    entries = [ExperienceEntry(i % 3, 0.05 * i, 0.01 * i) for i in range(N)]
    rec = store.add_experience(
        1, 1, run_id, entries, (strip(i) for i in range(N)), codec="png",
        info={"condition": "16:47-dusk"},
    )  # fmt: skip
    return rec.id


def test_an_experience_round_trips_with_its_strips_and_offsets(store: RouteStore) -> None:
    exp_id = keep(store)
    rec = store.experience(exp_id)
    assert (rec.route_id, rec.reference_set_id, rec.run_id, rec.count) == (1, 1, 1, N)
    assert rec.bytes > 0 and rec.info == {"condition": "16:47-dusk"}
    assert [e.id for e in store.experiences(1)] == [exp_id]
    assert store.experiences(1, reference_set_id=2) == []
    seqs, d, off = store.experience_table(exp_id)
    assert seqs.tolist() == [0, 1, 2, 0, 1]
    np.testing.assert_allclose(d, 0.05 * np.arange(N))
    np.testing.assert_allclose(off, 0.01 * np.arange(N))
    np.testing.assert_array_equal(store.experience_images(exp_id, 1, 4), np.stack(
        [strip(i) for i in range(1, 4)]
    ))
    np.testing.assert_array_equal(store.experience_images_at(exp_id, [0, 4])[1], strip(4))
    with pytest.raises(RecordNotFound, match=r"no references 3\.\.5"):
        store.experience_images(exp_id, 3, 6)
    with pytest.raises(ValueError, match="increasing"):
        store.experience_images_at(exp_id, [2, 1])


def test_the_windowed_source_splits_front_and_rear(store: RouteStore) -> None:
    exp_id = keep(store)
    src = ExperienceReferences(
        store, exp_id, n_references=N, height=70, front_width=FRONT, rear_width=REAR, block=2
    )
    try:
        assert src.front_shape == (70, FRONT) and src.rear_shape == (70, REAR)
        np.testing.assert_array_equal(src.front(1, 4), np.stack(
            [strip(i)[:, :FRONT] for i in range(1, 4)]
        ))
        np.testing.assert_array_equal(src.rear(4, 5)[0], strip(4)[:, FRONT:])
        np.testing.assert_array_equal(src.front_at(np.array([0, 3]))[1], strip(3)[:, :FRONT])
    finally:
        src.close()


def test_bad_experiences_are_refused(store: RouteStore) -> None:
    entries = [ExperienceEntry(0, 0.0, 0.0)] * (N - 1)
    with pytest.raises(ValueError, match="has 5 references, the experience 4"):
        store.add_experience(1, 1, 1, entries, [strip(0)] * (N - 1))
    other = store.create_route("other")
    with pytest.raises(RecordNotFound, match="no reference set 1"):
        store.add_experience(other, 1, None, [ExperienceEntry(0, 0.0, 0.0)] * N, [strip(0)] * N)
    with pytest.raises(ValueError, match="but 4 images"):
        store.add_experience(1, 1, 1, [ExperienceEntry(0, 0.0, 0.0)] * N, [strip(0)] * 4)
    assert store.experiences(1) == []  # nothing half-stored
    with pytest.raises(RecordNotFound):
        store.experience(99)
    with pytest.raises(RecordNotFound):
        store.delete_experience(99)


def test_an_experience_outlives_its_runs_samples_and_goes_with_its_route(
    store: RouteStore,
) -> None:
    exp_id = keep(store)
    assert store.drop_run_samples(1) == 3
    np.testing.assert_array_equal(store.experience_images(exp_id, 0, 1)[0], strip(0))
    with pytest.raises(RecordNotFound, match="no recorded steps"):
        store.run_sample_images(1, [0])
    second = keep(store, run_id=None)
    store.delete_experience(second)
    assert [e.id for e in store.experiences(1)] == [exp_id]
    store.delete_route(1)
    with pytest.raises(RecordNotFound):
        store.experience(exp_id)
    left = store._conn().execute("SELECT COUNT(*) FROM experience_frames").fetchone()[0]
    assert left == 0


def test_run_sample_images_come_in_the_order_asked(store: RouteStore) -> None:
    got = store.run_sample_images(1, [2, 0, 2])
    np.testing.assert_array_equal(got[0], run_sample(2).panorama)
    np.testing.assert_array_equal(got[1], run_sample(0).panorama)
    np.testing.assert_array_equal(got[2], got[0])


def test_a_version_3_database_gains_the_experience_tables(tmp_path: Path) -> None:
    conn = sqlite3.connect(tmp_path / "retrace.sqlite", isolation_level=None)
    for step in MIGRATIONS[:3]:
        step(conn)
    conn.execute("INSERT INTO routes (name, created_unix_s, complete) VALUES ('old', 1.0, 1)")
    conn.close()
    with RouteStore.open_in(tmp_path) as store:
        assert store.schema_version == SCHEMA_VERSION == 5
        assert store.route(1).name == "old" and store.experiences(1) == []
        indexes = store._conn().execute(
            "SELECT name FROM sqlite_master WHERE type = 'index' AND tbl_name = 'experiences'"
        ).fetchall()
        assert {name for (name,) in indexes} == {"experiences_route", "experiences_run"}
    # the last step again (another process that read version 4 too) changes nothing
    conn = sqlite3.connect(tmp_path / "retrace.sqlite", isolation_level=None)
    conn.execute("PRAGMA user_version = 4")
    MIGRATIONS[4](conn)
    assert conn.execute("PRAGMA user_version").fetchone()[0] == 5 and not conn.in_transaction
    conn.close()


def test_a_runs_experience_is_found_by_index(store: RouteStore) -> None:
    plan = store._conn().execute(
        "EXPLAIN QUERY PLAN SELECT id FROM experiences WHERE run_id = ? ORDER BY id LIMIT 1",
        (1,),
    ).fetchall()
    assert any("experiences_run" in str(row[-1]) for row in plan), plan
