"""Route database: round trips, schema versions, concurrency and crash safety."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest

from core.types import Pose2D
from server.store import (
    SCHEMA_VERSION,
    RecordNotFound,
    ReferenceEntry,
    RouteStore,
    RunSample,
    StoreError,
    TeachFrame,
)
from server.store.images import decode_image, encode_image

REPO = Path(__file__).resolve().parents[3]


def panorama(seed: int, shape: tuple[int, int] = (70, 360)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = np.linspace(0, 255, shape[1], dtype=np.float64)[None, :] * np.ones((shape[0], 1))
    return np.clip(base + rng.normal(0, 20, shape), 0, 255).astype(np.uint8)


def frame(i: int, truth: bool = True) -> TeachFrame:
    return TeachFrame(
        stamp_s=0.1 * i,
        x_m=0.05 * i,
        y_m=0.0,
        theta_rad=0.01 * i,
        left_m=0.05 * i,
        right_m=0.051 * i,
        panorama=panorama(i),
        truth=Pose2D(0.05 * i + 1.0, 0.2, 0.0) if truth else None,
    )


def run_sample(i: int) -> RunSample:
    return RunSample(
        seq=i,
        t_s=0.1 * i,
        panorama=panorama(10 + i),
        odo_left_m=0.01 * i,
        odo_right_m=0.02,
        odo_dtheta_rad=-0.001,
        x_m=float(i),
        y_m=0.5,
        theta_rad=0.25,
        cmd_v_mps=0.6,
        cmd_omega_radps=-0.1 * i,
        sent_v_mps=0.3,
        sent_omega_radps=-0.1 * i,
        progress=i / 3,
        distance_m=0.1 * i,
        localisation_ok=i != 1,
        at_end=i == 2,
        truth=None if i == 0 else Pose2D(1.0, 2.0, 3.0),
        diagnostics={"theta_delta_rad": np.float64(0.5), "refs": np.arange(3)},
    )


@pytest.mark.parametrize("codec", ["png", "raw"])
def test_image_codecs_are_lossless(codec: str) -> None:
    img = panorama(3, (13, 41))
    assert np.array_equal(decode_image(encode_image(img, codec), codec), img)


def test_image_codec_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="uint8"):
        encode_image(np.zeros((4, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="codec"):
        encode_image(np.zeros((4, 4), dtype=np.uint8), "gif")


def test_teach_round_trip(tmp_path: Path) -> None:
    with RouteStore.open_in(tmp_path / "db") as store:
        assert (tmp_path / "db" / "retrace.sqlite").is_file()
        assert store.schema_version == SCHEMA_VERSION
        rid = store.create_route("  lab loop ", world="campus", condition="12:37-sunny")
        for i in range(6):
            assert store.add_teach_frame(rid, frame(i, truth=i % 2 == 0)) == i
        rec = store.route(rid)
        assert rec.name == "lab loop" and not rec.complete and rec.frames == 6
        assert rec.length_m == pytest.approx(0.25)
        done = store.finish_route(rid)
        assert done.complete
        with pytest.raises(StoreError, match="complete"):
            store.add_teach_frame(rid, frame(7))
        frames = store.teach_frames(rid)
        assert len(frames) == 6
        assert frames.panoramas is not None
        for i in range(6):
            assert np.array_equal(frames.panoramas[i], panorama(i))
        np.testing.assert_array_equal(frames.poses[:, 0], 0.05 * np.arange(6))
        np.testing.assert_array_equal(frames.wheels[:, 1], 0.051 * np.arange(6))
        assert np.isnan(frames.truth[1]).all() and frames.truth[2, 0] == pytest.approx(1.1)
        light = store.teach_frames(rid, images=False)
        assert light.panoramas is None and len(light) == 6
        assert np.array_equal(store.teach_image(rid, 4), panorama(4))
        assert [r.id for r in store.routes()] == [rid]
        assert store.rename_route(rid, "renamed").name == "renamed"
        with pytest.raises(ValueError, match="non-empty"):
            store.rename_route(rid, "  ")


def test_reference_sets_and_runs_round_trip(tmp_path: Path) -> None:
    with RouteStore.open_in(tmp_path) as store:
        rid = store.create_route("r")
        for i in range(4):
            store.add_teach_frame(rid, frame(i))
        store.finish_route(rid)
        entries = [ReferenceEntry(0, 0.0, False), ReferenceEntry(3, 0.15, True)]
        imgs = [panorama(0)[:, 90:270], panorama(3)[:, 90:270]]
        ref = store.add_reference_set(rid, {"max_separation_m": 0.35}, entries, imgs, length_m=0.15)
        assert ref.count == 2 and ref.entries == tuple(entries)
        assert ref.bytes == sum(len(encode_image(i)) for i in imgs)
        assert ref.bytes_per_km == pytest.approx(ref.bytes / 0.00015)
        assert store.latest_reference_set(rid) == ref
        got = store.reference_images(ref.id)
        assert got.shape == (2, 70, 180) and np.array_equal(got[1], imgs[1])

        run = store.create_run(rid, ref.id, method="zk", params={"k": 1}, condition="9:38-sunny")
        samples = [run_sample(i) for i in range(3)]
        for s in samples:
            store.add_run_sample(run, s)
        rec = store.finish_run(
            run, state="completed", stop_code=None, stop_reason=None, metrics={"a": 1.5}
        )
        assert rec.state == "completed" and rec.frames == 3 and rec.metrics == {"a": 1.5}
        assert rec.condition == "9:38-sunny" and rec.params == {"k": 1}
        back = store.run_samples(run)
        for a, b in zip(samples, back, strict=True):
            assert np.array_equal(a.panorama, b.panorama)
            assert a.cmd_omega_radps == b.cmd_omega_radps and a.odo_left_m == b.odo_left_m
            assert (a.localisation_ok, a.at_end, a.truth) == (b.localisation_ok, b.at_end, b.truth)
        assert back[1].diagnostics == {"theta_delta_rad": 0.5, "refs": [0, 1, 2]}
        assert [r.id for r in store.runs(rid)] == [run] and store.runs(rid + 1) == []

        store.delete_route(rid)
        with pytest.raises(RecordNotFound):
            store.run(run)
        with pytest.raises(RecordNotFound):
            store.reference_set(ref.id)
        assert store._conn().execute("SELECT COUNT(*) FROM run_samples").fetchone()[0] == 0
        assert store._conn().execute("SELECT COUNT(*) FROM teach_frames").fetchone()[0] == 0


def test_unknown_ids_raise_not_found(tmp_path: Path) -> None:
    with RouteStore.open_in(tmp_path) as store:
        for call in (
            lambda: store.route(9),
            lambda: store.finish_route(9),
            lambda: store.delete_route(9),
            lambda: store.add_teach_frame(9, frame(0)),
            lambda: store.run(9),
            lambda: store.teach_image(9, 0),
        ):
            with pytest.raises(RecordNotFound):
                call()


def _running_run(store: RouteStore) -> int:
    """A route with one reference and a run started on it (state ``running``)."""
    rid = store.create_route("r")
    store.add_teach_frame(rid, frame(0))
    ref = store.add_reference_set(
        rid, {}, [ReferenceEntry(0, 0, False)], [panorama(0)], length_m=0.0
    )
    return store.create_run(rid, ref.id, method="zk", params={})


def test_running_runs_are_marked_interrupted_on_open(tmp_path: Path) -> None:
    with RouteStore.open_in(tmp_path) as store:
        run = _running_run(store)
    with RouteStore.open_in(tmp_path) as store:
        rec = store.run(run)
        assert rec.state == "stopped" and rec.stop_code == "interrupted"


def test_a_second_open_store_leaves_the_running_runs_of_the_first_alone(tmp_path: Path) -> None:
    """`retrace replay` beside a console that is running a run (or an analysis script beside
    an evaluation) must not mark that run interrupted; once every store is closed, the next
    opener does (the running process is gone)."""
    first = RouteStore.open_in(tmp_path)
    run = _running_run(first)
    with RouteStore.open_in(tmp_path) as second:
        assert second.run(run).state == "running"
    code = (  # another process, as `retrace replay` is
        "import sys; from server.store.db import RouteStore\n"
        "with RouteStore.open_in(sys.argv[1]) as s: print(s.run(int(sys.argv[2])).state)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path), str(run)],
        capture_output=True, text=True, check=True, timeout=60,
    )  # fmt: skip
    assert out.stdout.strip() == "running"
    assert first.run(run).state == "running"
    first.close()
    with RouteStore.open_in(tmp_path) as third:
        rec = third.run(run)
        assert rec.state == "stopped" and rec.stop_code == "interrupted"


def test_schema_version_newer_than_code_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "retrace.sqlite"
    RouteStore(path).close()
    with sqlite3.connect(path) as conn:
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    with pytest.raises(StoreError, match="schema version"):
        RouteStore(path)


def test_not_a_database_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "retrace.sqlite"
    path.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StoreError):
        RouteStore(path)


def test_concurrent_writers_from_threads(tmp_path: Path) -> None:
    store = RouteStore.open_in(tmp_path, synchronous="NORMAL")
    ids = [store.create_route(f"r{k}") for k in range(3)]
    errors: list[BaseException] = []

    def writer(rid: int) -> None:
        try:
            for i in range(15):
                store.add_teach_frame(rid, frame(i))
                store.routes()
        except BaseException as error:  # collected and asserted below
            errors.append(error)

    threads = [threading.Thread(target=writer, args=(rid,)) for rid in ids]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert [store.route(rid).frames for rid in ids] == [15, 15, 15]
    assert list(store.teach_frames(ids[1]).seq) == list(range(15))
    store.close()


WRITER = textwrap.dedent(
    """
    import sys
    from core.types import Pose2D
    from server.store import RouteStore, TeachFrame
    import numpy as np
    store = RouteStore(sys.argv[1])
    rid = store.create_route("partial")
    rng = np.random.default_rng(0)
    i = 0
    while True:
        img = rng.integers(0, 256, (70, 360), dtype=np.uint8)
        store.add_teach_frame(rid, TeachFrame(i * 0.1, i * 0.05, 0.0, 0.0, i * 0.05, i * 0.05,
                                              img, Pose2D(i * 0.05, 0.0, 0.0)))
        print(rid, i, flush=True)
        i += 1
    """
)


def test_sigkill_during_teaching_keeps_partial_route_and_other_routes(tmp_path: Path) -> None:
    path = tmp_path / "retrace.sqlite"
    with RouteStore(path) as store:
        other = store.create_route("finished")
        for i in range(5):
            store.add_teach_frame(other, frame(i))
        store.finish_route(other)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    child = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True, env=env
    )
    assert child.stdout is not None
    last = -1
    partial = -1
    for line in child.stdout:
        partial, last = (int(v) for v in line.split())
        if last >= 25:
            break
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL
    with RouteStore(path) as store:
        assert store.integrity_check() == "ok"
        rec = store.route(partial)
        assert rec.name == "partial" and not rec.complete
        # Everything acknowledged before the kill is there (maybe one more, committed after
        # the last print), contiguous and readable.
        assert rec.frames >= last + 1
        frames = store.teach_frames(partial)
        assert list(frames.seq) == list(range(rec.frames))
        assert frames.panoramas is not None and frames.panoramas.shape[1:] == (70, 360)
        done = store.route(other)
        assert done.complete and done.frames == 5
        kept = store.teach_frames(other)
        assert kept.panoramas is not None
        assert all(np.array_equal(kept.panoramas[i], panorama(i)) for i in range(5))
        # The incomplete route can still be finished later by its owner.
        assert store.finish_route(partial).complete


def _recorded_run(store: RouteStore, n: int) -> int:
    rid = store.create_route("r")
    store.add_teach_frame(rid, frame(0))
    ref = store.add_reference_set(rid, {}, [ReferenceEntry(0, 0, False)], [panorama(0)], length_m=0)
    run = store.create_run(rid, ref.id, method="zk", params={}, info={"start_distance_m": 0.0})
    for i in range(n):
        store.add_run_sample(run, run_sample(i))
    return run


def _db_bytes(store: RouteStore) -> int:
    """The database file plus its write-ahead log (bytes)."""
    wal = store.path.with_name(store.path.name + "-wal")
    return store.path.stat().st_size + (wal.stat().st_size if wal.exists() else 0)


def test_dropping_a_runs_samples_keeps_its_record_and_frees_the_space(tmp_path: Path) -> None:
    with RouteStore.open_in(tmp_path) as store:
        run = _recorded_run(store, 40)
        with pytest.raises(ValueError, match="still running"):
            store.drop_run_samples(run)
        store.finish_run(run, state="completed", stop_code=None, stop_reason=None,
                         metrics={"lateral_cm": 1.0})  # fmt: skip
        full = _db_bytes(store)
        assert store.drop_run_samples(run) == 40
        rec = store.run(run)
        assert rec.state == "completed" and rec.frames == 40
        assert rec.metrics == {"lateral_cm": 1.0}
        assert rec.info == {"start_distance_m": 0.0, "samples_dropped": 40}
        assert store.run_samples(run) == []
        store.vacuum()
        assert _db_bytes(store) < full / 4, (_db_bytes(store), full)
        with pytest.raises(RecordNotFound):
            store.drop_run_samples(run + 1)


def test_replaying_a_run_without_its_samples_says_why(tmp_path: Path) -> None:
    from server.services.errors import InvalidRequest
    from server.services.replay import replay_run

    with RouteStore.open_in(tmp_path) as store:
        run = _recorded_run(store, 3)
        store.finish_run(run, state="completed", stop_code=None, stop_reason=None)
        store.drop_run_samples(run)
        with pytest.raises(InvalidRequest, match="--keep-recordings"):
            replay_run(store, run)


def _route_with_run(store: RouteStore) -> tuple[int, int]:
    rid = store.create_route("r")
    for i in range(4):
        store.add_teach_frame(rid, frame(i))
    store.finish_route(rid)
    entries = [ReferenceEntry(0, 0.0, False), ReferenceEntry(3, 0.15, True)]
    imgs = [panorama(0)[:, 90:270], panorama(3)[:, 90:270]]
    ref = store.add_reference_set(rid, {}, entries, imgs, length_m=0.15)
    run = store.create_run(rid, ref.id, method="zk", params={})
    store.add_run_sample(run, run_sample(0))
    return rid, run


def test_ids_are_never_reused_after_a_delete(tmp_path: Path) -> None:
    with RouteStore.open_in(tmp_path) as store:
        first_route, first_run = _route_with_run(store)
        store.delete_route(first_route)  # the highest ids go
        second_route, second_run = _route_with_run(store)
        assert second_route > first_route and second_run > first_run


def test_a_version_1_database_migrates_keeping_rows_and_ids(tmp_path: Path) -> None:
    from server.store.db import _SCHEMA_V1

    conn = sqlite3.connect(tmp_path / "retrace.sqlite")
    conn.executescript("BEGIN;" + _SCHEMA_V1 + "PRAGMA user_version = 1; COMMIT;")
    conn.executescript(
        """
        INSERT INTO routes (id, name, created_unix_s, complete) VALUES (7, 'old', 1.0, 1);
        INSERT INTO reference_sets (id, route_id, created_unix_s, params, count, bytes,
            length_m) VALUES (3, 7, 1.0, '{}', 0, 0, 0.0);
        INSERT INTO runs (id, route_id, reference_set_id, method, state, started_unix_s,
            params) VALUES (41, 7, 3, 'zk', 'completed', 1.0, '{}');
        """
    )
    conn.commit()
    conn.close()
    with RouteStore.open_in(tmp_path) as store:
        assert store.schema_version == SCHEMA_VERSION
        assert store.route(7).name == "old" and store.run(41).route_id == 7
        for table in ("routes", "reference_sets", "runs"):
            sql = store._conn().execute(
                "SELECT sql FROM sqlite_master WHERE name = ?", (table,)
            ).fetchone()[0]
            assert "AUTOINCREMENT" in sql, table
        _, run = _route_with_run(store)
        assert run == 42
        store.delete_route(7)  # cascades still work after the rebuild
        with pytest.raises(RecordNotFound):
            store.run(41)
        assert store.integrity_check() == "ok"
