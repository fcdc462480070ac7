"""The route database: one SQLite file (WAL) holding routes, teaching frames, reference sets,
runs and run samples.

Durability: every teaching frame and run sample is its own transaction, committed with
``synchronous = FULL`` in WAL mode, so a crash or power cut keeps everything recorded up to
the last frame and can never damage other routes (SQLite's atomic commit). A route is created
``complete = 0`` and only `finish_route` sets it to 1, so a route whose teaching was cut short
stays marked incomplete. Runs still ``running`` when the store is opened by the only process
that has it open are from a process that died: `RouteStore.__init__` marks them stopped
("interrupted"). Every open store holds a shared `flock` on ``<database>.lock`` for its
lifetime and marks only when it could take that lock exclusively first, so a second opener
(`retrace replay` or `retrace export` beside a running console, an analysis script beside an
evaluation) leaves the running runs of the first alone.

Thread safety: one SQLite connection per thread (``threading.local``); SQLite serialises
writers and WAL lets readers run alongside a writer.

Schema versions are `PRAGMA user_version`; `MIGRATIONS[k]` upgrades version k to k + 1 and runs
in one transaction. A database newer than this code raises `StoreError`.
"""

from __future__ import annotations

import fcntl
import itertools
import json
import math
import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core.types import Pose2D
from server.store.images import decode_image, encode_image

DB_FILENAME = "retrace.sqlite"


class StoreError(Exception):
    """The database cannot be used (newer schema, corrupt file, bad request)."""


class RecordNotFound(StoreError, KeyError):
    """No row with that id."""

    def __str__(self) -> str:  # KeyError's own would quote the message
        return str(self.args[0]) if self.args else "not found"


# ---------------------------------------------------------------------------- schema

_SCHEMA_V1 = """
CREATE TABLE routes (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    created_unix_s REAL NOT NULL,
    complete INTEGER NOT NULL DEFAULT 0,
    frames INTEGER NOT NULL DEFAULT 0,
    length_m REAL NOT NULL DEFAULT 0.0,
    world TEXT,
    condition TEXT,
    info TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE teach_frames (
    route_id INTEGER NOT NULL REFERENCES routes(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    stamp_s REAL NOT NULL,
    x_m REAL NOT NULL, y_m REAL NOT NULL, theta_rad REAL NOT NULL,
    left_m REAL NOT NULL, right_m REAL NOT NULL,
    truth_x_m REAL, truth_y_m REAL, truth_theta_rad REAL,
    codec TEXT NOT NULL,
    image BLOB NOT NULL,
    PRIMARY KEY (route_id, seq)
);
CREATE TABLE reference_sets (
    id INTEGER PRIMARY KEY,
    route_id INTEGER NOT NULL REFERENCES routes(id) ON DELETE CASCADE,
    created_unix_s REAL NOT NULL,
    params TEXT NOT NULL,
    count INTEGER NOT NULL,
    bytes INTEGER NOT NULL,
    length_m REAL NOT NULL
);
CREATE TABLE reference_frames (
    set_id INTEGER NOT NULL REFERENCES reference_sets(id) ON DELETE CASCADE,
    idx INTEGER NOT NULL,
    frame_seq INTEGER NOT NULL,
    distance_m REAL NOT NULL,
    sharp_turn INTEGER NOT NULL,
    codec TEXT NOT NULL,
    image BLOB NOT NULL,
    PRIMARY KEY (set_id, idx)
);
CREATE TABLE runs (
    id INTEGER PRIMARY KEY,
    route_id INTEGER NOT NULL REFERENCES routes(id) ON DELETE CASCADE,
    reference_set_id INTEGER NOT NULL REFERENCES reference_sets(id) ON DELETE CASCADE,
    method TEXT NOT NULL,
    state TEXT NOT NULL,
    started_unix_s REAL NOT NULL,
    ended_unix_s REAL,
    progress REAL NOT NULL DEFAULT 0.0,
    frames INTEGER NOT NULL DEFAULT 0,
    stop_code TEXT,
    stop_reason TEXT,
    condition TEXT,
    params TEXT NOT NULL,
    metrics TEXT NOT NULL DEFAULT '{}',
    info TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE run_samples (
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    t_s REAL NOT NULL,
    odo_left_m REAL NOT NULL, odo_right_m REAL NOT NULL, odo_dtheta_rad REAL NOT NULL,
    x_m REAL NOT NULL, y_m REAL NOT NULL, theta_rad REAL NOT NULL,
    truth_x_m REAL, truth_y_m REAL, truth_theta_rad REAL,
    cmd_v_mps REAL NOT NULL, cmd_omega_radps REAL NOT NULL,
    sent_v_mps REAL NOT NULL, sent_omega_radps REAL NOT NULL,
    progress REAL NOT NULL,
    distance_m REAL NOT NULL,
    localisation_ok INTEGER NOT NULL,
    at_end INTEGER NOT NULL,
    diagnostics TEXT NOT NULL DEFAULT '{}',
    codec TEXT NOT NULL,
    image BLOB NOT NULL,
    PRIMARY KEY (run_id, seq)
);
CREATE INDEX reference_sets_route ON reference_sets(route_id);
CREATE INDEX runs_route ON runs(route_id);
"""


def _migrate_0_to_1(conn: sqlite3.Connection) -> None:
    conn.executescript("BEGIN;" + _SCHEMA_V1 + "PRAGMA user_version = 1; COMMIT;")


#: Tables whose ids the console shows: rebuilt with AUTOINCREMENT in version 2.
_NEVER_REUSED_IDS = ("routes", "reference_sets", "runs")


def _migrate_1_to_2(conn: sqlite3.Connection) -> None:
    """Ids are never reused: a deleted run's (route's, reference set's) id never names
    another one (version 1 reused the highest id after a delete). Rebuilds each table with
    ``INTEGER PRIMARY KEY AUTOINCREMENT``, keeping every row and id."""
    conn.execute("PRAGMA foreign_keys = OFF")  # no cascades while tables are swapped
    try:
        script = ["BEGIN;"]
        for table in _NEVER_REUSED_IDS:
            sql, = conn.execute(
                "SELECT sql FROM sqlite_master WHERE type = 'table' AND name = ?", (table,)
            ).fetchone()
            indexes = conn.execute(
                "SELECT sql FROM sqlite_master WHERE type = 'index' AND tbl_name = ? "
                "AND sql IS NOT NULL",
                (table,),
            ).fetchall()
            new_sql = sql.replace(f"CREATE TABLE {table}", f"CREATE TABLE {table}_v2", 1)
            new_sql = new_sql.replace(
                "id INTEGER PRIMARY KEY,", "id INTEGER PRIMARY KEY AUTOINCREMENT,", 1
            )
            script += [
                new_sql + ";",
                f"INSERT INTO {table}_v2 SELECT * FROM {table};",
                f"DROP TABLE {table};",
                f"ALTER TABLE {table}_v2 RENAME TO {table};",
                *(index_sql + ";" for (index_sql,) in indexes),
            ]
        script.append("PRAGMA user_version = 2;")
        conn.executescript("\n".join(script))
        problems = conn.execute("PRAGMA foreign_key_check").fetchall()
        if problems:  # nothing is committed: the database stays at version 1
            conn.execute("ROLLBACK")
            raise StoreError(f"foreign keys broken by the version 2 migration: {problems[:3]}")
        conn.execute("COMMIT")
    finally:
        conn.execute("PRAGMA foreign_keys = ON")


_SCHEMA_V3 = """
CREATE TABLE places (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    name TEXT NOT NULL,
    route_id INTEGER NOT NULL REFERENCES routes(id) ON DELETE CASCADE,
    distance_m REAL NOT NULL,
    created_unix_s REAL NOT NULL
);
CREATE TABLE junctions (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    route_a INTEGER NOT NULL REFERENCES routes(id) ON DELETE CASCADE,
    distance_a_m REAL NOT NULL,
    route_b INTEGER NOT NULL REFERENCES routes(id) ON DELETE CASCADE,
    distance_b_m REAL NOT NULL,
    relative_heading_deg REAL NOT NULL,
    confidence REAL NOT NULL,
    source TEXT NOT NULL CHECK (source IN ('teach', 'scan', 'operator')),
    created_unix_s REAL NOT NULL,
    removed_unix_s REAL,
    CHECK (route_a <> route_b)
);
CREATE TABLE missions (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    state TEXT NOT NULL,
    method TEXT NOT NULL,
    goal_place_id INTEGER REFERENCES places(id) ON DELETE SET NULL,
    goal_route_id INTEGER REFERENCES routes(id) ON DELETE CASCADE,
    goal_distance_m REAL NOT NULL,
    created_unix_s REAL NOT NULL,
    ended_unix_s REAL,
    leg INTEGER NOT NULL DEFAULT 0,
    progress REAL NOT NULL DEFAULT 0.0,
    stop_reason TEXT,
    metrics TEXT NOT NULL DEFAULT '{}',
    info TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE mission_legs (
    mission_id INTEGER NOT NULL REFERENCES missions(id) ON DELETE CASCADE,
    idx INTEGER NOT NULL,
    route_id INTEGER NOT NULL REFERENCES routes(id) ON DELETE CASCADE,
    from_m REAL NOT NULL,
    to_m REAL NOT NULL,
    direction TEXT NOT NULL CHECK (direction IN ('forward', 'reverse')),
    run_id INTEGER REFERENCES runs(id) ON DELETE SET NULL,
    state TEXT NOT NULL DEFAULT 'pending',
    metrics TEXT NOT NULL DEFAULT '{}',
    PRIMARY KEY (mission_id, idx)
);
CREATE INDEX places_route ON places(route_id);
CREATE INDEX junctions_a ON junctions(route_a);
CREATE INDEX junctions_b ON junctions(route_b);
CREATE INDEX mission_legs_route ON mission_legs(route_id);
"""


def _migrate_2_to_3(conn: sqlite3.Connection) -> None:
    """The network of routes (issue 16): places, junctions (an operator-removed one is kept
    with `removed_unix_s` so that a re-scan does not find it again), missions and their legs.
    Every row goes with a route it stands on."""
    conn.executescript("BEGIN;" + _SCHEMA_V3 + "PRAGMA user_version = 3; COMMIT;")


_SCHEMA_V4 = """
CREATE TABLE experiences (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    route_id INTEGER NOT NULL REFERENCES routes(id) ON DELETE CASCADE,
    reference_set_id INTEGER NOT NULL REFERENCES reference_sets(id) ON DELETE CASCADE,
    run_id INTEGER REFERENCES runs(id) ON DELETE SET NULL,
    created_unix_s REAL NOT NULL,
    count INTEGER NOT NULL,
    bytes INTEGER NOT NULL,
    info TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE experience_frames (
    experience_id INTEGER NOT NULL REFERENCES experiences(id) ON DELETE CASCADE,
    idx INTEGER NOT NULL,
    sample_seq INTEGER NOT NULL,
    distance_m REAL NOT NULL,
    offset_rad REAL NOT NULL,
    codec TEXT NOT NULL,
    image BLOB NOT NULL,
    PRIMARY KEY (experience_id, idx)
);
CREATE INDEX experiences_route ON experiences(route_id);
"""


def _migrate_3_to_4(conn: sqlite3.Connection) -> None:
    """Experiences of a route (issue 18): per kept run, one strip per reference of the set
    it aligns with, with the frame's heading offset. The strips are copies, so an experience
    outlives its run's recorded samples (`drop_run_samples`); it goes with its route or its
    reference set, and keeps its strips (run_id NULL) should its run ever be deleted."""
    conn.executescript("BEGIN;" + _SCHEMA_V4 + "PRAGMA user_version = 4; COMMIT;")


def _migrate_4_to_5(conn: sqlite3.Connection) -> None:
    """An index on experiences.run_id: "which experience was this run kept as" (`kept_as`
    of a run, `kept_runs` of a listing) and a run's deletion (ON DELETE SET NULL) look the
    run up there, which was a scan of the table."""
    conn.executescript(
        "BEGIN; CREATE INDEX IF NOT EXISTS experiences_run ON experiences(run_id);"
        " PRAGMA user_version = 5; COMMIT;"
    )


#: MIGRATIONS[k] upgrades a version-k database to version k + 1.
MIGRATIONS: tuple[Callable[[sqlite3.Connection], None], ...] = (
    _migrate_0_to_1,
    _migrate_1_to_2,
    _migrate_2_to_3,
    _migrate_3_to_4,
    _migrate_4_to_5,
)
SCHEMA_VERSION = len(MIGRATIONS)


# ---------------------------------------------------------------------------- records


@dataclass(frozen=True, slots=True)
class RouteDeletion:
    """What went with a deleted route: its places `(id, name)`, junctions and missions."""

    route_id: int
    places: tuple[tuple[int, str], ...]
    junctions: tuple[int, ...]
    missions: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class TeachFrame:
    """One recorded teaching frame.

    `x_m, y_m, theta_rad` and `left_m, right_m` are the robot's odometry (cumulative);
    `truth` is the simulator's ground truth (None on real hardware).
    """

    stamp_s: float
    x_m: float
    y_m: float
    theta_rad: float
    left_m: float
    right_m: float
    panorama: NDArray[np.uint8]
    truth: Pose2D | None = None


@dataclass(frozen=True, slots=True)
class TeachFrames:
    """All teaching frames of a route as arrays (N frames).

    Attributes
    ----------
    seq : (N,) int
    stamps_s : (N,) float
    poses : (N, 3) float  odometry x_m, y_m, theta_rad
    wheels : (N, 2) float  cumulative left_m, right_m
    truth : (N, 3) float  ground truth (NaN where unknown)
    panoramas : (N, H, W) uint8, or None when loaded without images
    """

    seq: NDArray[np.int64]
    stamps_s: NDArray[np.float64]
    poses: NDArray[np.float64]
    wheels: NDArray[np.float64]
    truth: NDArray[np.float64]
    panoramas: NDArray[np.uint8] | None

    def __len__(self) -> int:
        return int(self.seq.shape[0])


@dataclass(frozen=True, slots=True)
class RouteRecord:
    id: int
    name: str
    created_unix_s: float
    complete: bool
    frames: int
    length_m: float
    world: str | None
    condition: str | None
    info: dict[str, Any]


@dataclass(frozen=True, slots=True)
class ReferenceEntry:
    """One selected reference: which teaching frame, its along-route distance, sharp turn."""

    frame_seq: int
    distance_m: float
    sharp_turn: bool


@dataclass(frozen=True, slots=True)
class ReferenceSetRecord:
    id: int
    route_id: int
    created_unix_s: float
    params: dict[str, Any]
    count: int
    bytes: int
    length_m: float
    entries: tuple[ReferenceEntry, ...] = ()

    @property
    def bytes_per_km(self) -> float:
        return self.bytes / (self.length_m / 1000.0) if self.length_m > 0 else math.inf


@dataclass(frozen=True, slots=True)
class ExperienceEntry:
    """One reference of an experience: the run sample its strip was cut from, where that
    sample was localised along the route (m) and its heading offset (rad, `core.experiences`)."""

    sample_seq: int
    distance_m: float
    offset_rad: float


@dataclass(frozen=True, slots=True)
class ExperienceRecord:
    """A kept experience: its route, the reference set it aligns with, the run it came from
    (None once that run is gone), `count` strips of `bytes` encoded bytes."""

    id: int
    route_id: int
    reference_set_id: int
    run_id: int | None
    created_unix_s: float
    count: int
    bytes: int
    info: dict[str, Any]


@dataclass(frozen=True, slots=True)
class RunRecord:
    id: int
    route_id: int
    reference_set_id: int
    method: str
    state: str
    started_unix_s: float
    ended_unix_s: float | None
    progress: float
    frames: int
    stop_code: str | None
    stop_reason: str | None
    condition: str | None
    params: dict[str, Any]
    metrics: dict[str, Any]
    info: dict[str, Any]


@dataclass(frozen=True, slots=True)
class RunSample:
    """One navigation step of a run: the inputs fed to the navigator and its decisions.

    `odo_*` is the odometry increment given to `Navigator.step`; `x_m, y_m, theta_rad` the
    cumulative odometry; `cmd_*` the navigator's command, `sent_*` what went to the robot
    after the speed schedule and limits.
    """

    seq: int
    t_s: float
    panorama: NDArray[np.uint8]
    odo_left_m: float
    odo_right_m: float
    odo_dtheta_rad: float
    x_m: float
    y_m: float
    theta_rad: float
    cmd_v_mps: float
    cmd_omega_radps: float
    sent_v_mps: float
    sent_omega_radps: float
    progress: float
    distance_m: float
    localisation_ok: bool
    at_end: bool
    truth: Pose2D | None = None
    diagnostics: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------- store



def _teaching_tail(conn: sqlite3.Connection, route_id: int) -> Any:
    """(seq, x_m, y_m) of the last teaching frame of a route that takes frames, or None
    before its first; raises when there is no such route or it is complete."""
    row = conn.execute("SELECT complete FROM routes WHERE id = ?", (route_id,)).fetchone()
    if row is None:
        raise RecordNotFound(f"no route {route_id}")
    if row[0]:
        raise StoreError(f"route {route_id} is complete; it takes no more frames")
    return conn.execute(
        "SELECT seq, x_m, y_m FROM teach_frames WHERE route_id = ? ORDER BY seq DESC LIMIT 1",
        (route_id,),
    ).fetchone()

class RouteStore:
    """The route database at `path` (a ``.sqlite`` file; parent folders are created).

    Parameters
    ----------
    path:
        Database file, or ``":memory:"``-style paths are refused (crash safety needs a file).
    synchronous:
        SQLite ``synchronous`` pragma: ``"FULL"`` (default: every commit survives a power
        cut) or ``"NORMAL"`` (faster; a power cut may drop the last commits, never corrupts).
    image_codec:
        Codec of stored panoramas (``"png"`` lossless, default).
    """

    def __init__(
        self, path: Path | str, *, synchronous: str = "FULL", image_codec: str = "png"
    ) -> None:
        if synchronous not in ("FULL", "NORMAL"):
            raise ValueError(f"synchronous must be 'FULL' or 'NORMAL', got {synchronous!r}")
        self.path = Path(path)
        if str(path) == ":memory:":
            raise ValueError("the route store needs a file path, not ':memory:'")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.synchronous = synchronous
        self.image_codec = image_codec
        self._local = threading.local()
        self._all: list[sqlite3.Connection] = []
        self._all_lock = threading.Lock()
        self._closed = False
        self._opener_lock = -1
        self._migrate()
        if self._claim():  # the only open store: runs still "running" have no process
            self._mark_interrupted_runs()
            fcntl.flock(self._opener_lock, fcntl.LOCK_SH)

    @classmethod
    def open_in(cls, routes_db: Path | str, **kwargs: Any) -> RouteStore:
        """The store at ``<routes_db>/retrace.sqlite``."""
        return cls(Path(routes_db) / DB_FILENAME, **kwargs)

    # -------------------------------------------------------------- connections
    def _claim(self) -> bool:
        """Open ``<database>.lock`` and lock it: exclusively (True) when no other store has
        the database open, else shared (False). The lock lasts until `close` (or the
        process's end, however it ends)."""
        lock_path = self.path.with_name(self.path.name + ".lock")
        self._opener_lock = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._opener_lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fcntl.flock(self._opener_lock, fcntl.LOCK_SH)
            return False
        return True

    def _conn(self) -> sqlite3.Connection:
        if self._closed:
            raise StoreError("the route store is closed")
        conn: sqlite3.Connection | None = getattr(self._local, "conn", None)
        if conn is None:
            try:
                conn = sqlite3.connect(
                    self.path, timeout=10.0, isolation_level=None, check_same_thread=False
                )
                conn.execute("PRAGMA journal_mode = WAL")
                conn.execute(f"PRAGMA synchronous = {self.synchronous}")
                conn.execute("PRAGMA foreign_keys = ON")
                conn.execute("PRAGMA busy_timeout = 10000")
            except sqlite3.DatabaseError as error:
                raise StoreError(f"cannot open route database {self.path}: {error}") from error
            self._local.conn = conn
            with self._all_lock:
                self._all.append(conn)
        return conn

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        """One write transaction (BEGIN IMMEDIATE ... COMMIT, ROLLBACK on error)."""
        conn = self._conn()
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    def close(self) -> None:
        """Close every connection (checkpointing the WAL). Idempotent."""
        self._closed = True
        with self._all_lock:
            conns, self._all = self._all, []
            lock, self._opener_lock = self._opener_lock, -1
        for conn in conns:
            with suppress(sqlite3.Error):
                conn.close()
        if lock >= 0:
            os.close(lock)  # releases the opener lock

    def __enter__(self) -> RouteStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -------------------------------------------------------------- schema
    @property
    def schema_version(self) -> int:
        return int(self._conn().execute("PRAGMA user_version").fetchone()[0])

    def _migrate(self) -> None:
        conn = self._conn()
        try:
            version = int(conn.execute("PRAGMA user_version").fetchone()[0])
        except sqlite3.DatabaseError as error:
            raise StoreError(f"{self.path} is not a route database: {error}") from error
        if version > SCHEMA_VERSION:
            raise StoreError(
                f"{self.path} has schema version {version}; this Retrace knows up to "
                f"{SCHEMA_VERSION}"
            )
        for step in MIGRATIONS[version:]:
            step(conn)

    def _mark_interrupted_runs(self) -> None:
        with self._tx() as conn:
            conn.execute(
                "UPDATE runs SET state = 'stopped', stop_code = 'interrupted', "
                "stop_reason = 'interrupted: the process ended during the run', "
                "ended_unix_s = ? WHERE state = 'running'",
                (time.time(),),
            )

    # -------------------------------------------------------------- routes
    def create_route(
        self,
        name: str,
        *,
        world: str | None = None,
        condition: str | None = None,
        info: dict[str, Any] | None = None,
    ) -> int:
        """A new, incomplete route; returns its id."""
        name = _check_name(name)
        with self._tx() as conn:
            cur = conn.execute(
                "INSERT INTO routes (name, created_unix_s, world, condition, info) "
                "VALUES (?, ?, ?, ?, ?)",
                (name, time.time(), world, condition, json.dumps(info or {})),
            )
            return int(cur.lastrowid or 0)

    def add_teach_frame(self, route_id: int, frame: TeachFrame) -> int:
        """Append a frame (one durable transaction); returns its sequence number."""
        blob = encode_image(frame.panorama, self.image_codec)
        truth = frame.truth
        with self._tx() as conn:
            last = _teaching_tail(conn, route_id)
            seq = 0 if last is None else int(last[0]) + 1
            step = 0.0 if last is None else math.hypot(frame.x_m - last[1], frame.y_m - last[2])
            conn.execute(
                _INSERT_TEACH_FRAME,
                (
                    route_id,
                    seq,
                    frame.stamp_s,
                    frame.x_m,
                    frame.y_m,
                    frame.theta_rad,
                    frame.left_m,
                    frame.right_m,
                    None if truth is None else truth.x_m,
                    None if truth is None else truth.y_m,
                    None if truth is None else truth.theta_rad,
                    self.image_codec,
                    blob,
                ),
            )
            conn.execute(
                "UPDATE routes SET frames = frames + 1, length_m = length_m + ? WHERE id = ?",
                (step, route_id),
            )
            return seq

    def add_teach_frames(
        self, route_id: int, frames: Iterable[TeachFrame], *, batch: int = 1024
    ) -> int:
        """Append many frames in one transaction (imports, synthetic routes); returns how
        many. Encodes and inserts `batch` frames at a time, so memory stays bounded."""
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        count = 0
        length = 0.0
        with self._tx() as conn:
            last = _teaching_tail(conn, route_id)
            seq = 0 if last is None else int(last[0]) + 1
            prev = None if last is None else (float(last[1]), float(last[2]))
            rows: list[tuple[Any, ...]] = []
            for f in frames:
                if prev is not None:
                    length += math.hypot(f.x_m - prev[0], f.y_m - prev[1])
                prev = (f.x_m, f.y_m)
                t = f.truth
                rows.append((
                    route_id, seq + count, f.stamp_s, f.x_m, f.y_m, f.theta_rad, f.left_m,
                    f.right_m, None if t is None else t.x_m, None if t is None else t.y_m,
                    None if t is None else t.theta_rad, self.image_codec,
                    encode_image(f.panorama, self.image_codec),
                ))
                count += 1
                if len(rows) == batch:
                    conn.executemany(_INSERT_TEACH_FRAME, rows)
                    rows = []
            if rows:
                conn.executemany(_INSERT_TEACH_FRAME, rows)
            conn.execute(
                "UPDATE routes SET frames = frames + ?, length_m = length_m + ? WHERE id = ?",
                (count, length, route_id),
            )
        return count

    def finish_route(self, route_id: int) -> RouteRecord:
        """Mark a route complete (teaching ended normally)."""
        with self._tx() as conn:
            cur = conn.execute("UPDATE routes SET complete = 1 WHERE id = ?", (route_id,))
            if cur.rowcount == 0:
                raise RecordNotFound(f"no route {route_id}")
        return self.route(route_id)

    def route(self, route_id: int) -> RouteRecord:
        row = (
            self._conn()
            .execute(
                "SELECT id, name, created_unix_s, complete, frames, length_m, world, condition, "
                "info FROM routes WHERE id = ?",
                (route_id,),
            )
            .fetchone()
        )
        if row is None:
            raise RecordNotFound(f"no route {route_id}")
        return _route_record(row)

    def routes(self) -> list[RouteRecord]:
        rows = (
            self._conn()
            .execute(
                "SELECT id, name, created_unix_s, complete, frames, length_m, world, condition, "
                "info FROM routes ORDER BY id"
            )
            .fetchall()
        )
        return [_route_record(r) for r in rows]

    def rename_route(self, route_id: int, name: str) -> RouteRecord:
        name = _check_name(name)
        with self._tx() as conn:
            cur = conn.execute("UPDATE routes SET name = ? WHERE id = ?", (name, route_id))
            if cur.rowcount == 0:
                raise RecordNotFound(f"no route {route_id}")
        return self.route(route_id)

    def delete_route(self, route_id: int) -> RouteDeletion:
        """Delete a route and everything recorded for it (frames, references, runs, its
        places and junctions, the missions over it); returns what went with it."""
        with self._tx() as conn:
            places = tuple(
                (int(i), str(n))
                for i, n in conn.execute(
                    "SELECT id, name FROM places WHERE route_id = ? ORDER BY id", (route_id,)
                )
            )
            def ids(sql: str) -> tuple[int, ...]:
                return tuple(int(i) for (i,) in conn.execute(sql, (route_id,)))

            junctions = ids(
                "SELECT id FROM junctions WHERE (route_a = ?1 OR route_b = ?1) AND "
                "removed_unix_s IS NULL ORDER BY id"
            )
            missions = ids(
                "SELECT id FROM missions WHERE goal_route_id = ?1 OR id IN (SELECT mission_id "
                "FROM mission_legs WHERE route_id = ?1) ORDER BY id"
            )
            conn.execute(
                "DELETE FROM missions WHERE id IN (SELECT mission_id FROM mission_legs "
                "WHERE route_id = ?)",
                (route_id,),
            )
            cur = conn.execute("DELETE FROM routes WHERE id = ?", (route_id,))
            if cur.rowcount == 0:
                raise RecordNotFound(f"no route {route_id}")
        return RouteDeletion(route_id, places, junctions, missions)

    def teach_frames(self, route_id: int, *, images: bool = True) -> TeachFrames:
        """All frames of a route, in order (images decoded unless `images=False`)."""
        self.route(route_id)
        cols = (
            "seq, stamp_s, x_m, y_m, theta_rad, left_m, right_m, truth_x_m, truth_y_m, "
            "truth_theta_rad" + (", codec, image" if images else "")
        )
        conn = self._conn()
        (expected,) = conn.execute(
            "SELECT COUNT(*) FROM teach_frames WHERE route_id = ?", (route_id,)
        ).fetchone()
        cursor = conn.execute(
            f"SELECT {cols} FROM teach_frames WHERE route_id = ? ORDER BY seq", (route_id,)
        )
        # rows fetched a few thousand at a time into the arrays, allocated once: a long
        # route's numbers as Python tuples take ~40 times the memory of the arrays
        cap = int(expected)
        seq = np.empty(cap, np.int64)
        stamps, poses, wheels, truth = (np.empty((cap, k)) for k in (1, 3, 2, 3))
        n = 0
        pictures: list[NDArray[np.uint8]] = []
        while rows := cursor.fetchmany(_FETCH_ROWS):
            part = np.array([r[:10] for r in rows], dtype=np.float64).reshape(-1, 10)
            k = part.shape[0]
            if n + k > cap:  # frames added since the count (a route being taught)
                cap = n + k
                seq = np.concatenate([seq[:n], np.empty(k, np.int64)])
                stamps, poses, wheels, truth = (
                    np.concatenate([a[:n], np.empty((k, a.shape[1]))])
                    for a in (stamps, poses, wheels, truth)
                )
            seq[n : n + k] = part[:, 0]
            stamps[n : n + k] = part[:, 1:2]
            poses[n : n + k] = part[:, 2:5]
            wheels[n : n + k] = part[:, 5:7]
            truth[n : n + k] = part[:, 7:10]  # NULL -> NaN via float conversion of None
            n += k
            if images:
                pictures.extend(decode_image(r[11], r[10]) for r in rows)
        panoramas = None
        if images:
            empty = np.zeros((0, 0, 0), dtype=np.uint8)
            panoramas = np.stack(pictures) if pictures else empty
        return TeachFrames(
            seq=seq[:n],
            stamps_s=stamps[:n, 0],
            poses=poses[:n],
            wheels=wheels[:n],
            truth=truth[:n],
            panoramas=panoramas,
        )

    def iter_teach_images(
        self, route_id: int, *, batch: int = 256
    ) -> Iterator[tuple[int, NDArray[np.uint8]]]:
        """(seq, panorama) of every frame of a route in order, read `batch` frames at a time
        (one short query each), so a long route streams in bounded memory."""
        self.route(route_id)
        after = -1
        while True:
            rows = (
                self._conn()
                .execute(
                    "SELECT seq, codec, image FROM teach_frames WHERE route_id = ? AND seq > ? "
                    "ORDER BY seq LIMIT ?",
                    (route_id, after, batch),
                )
                .fetchall()
            )
            for seq, codec, blob in rows:
                yield int(seq), decode_image(blob, codec)
            if len(rows) < batch:
                return
            after = int(rows[-1][0])

    def teach_image(self, route_id: int, seq: int) -> NDArray[np.uint8]:
        row = (
            self._conn()
            .execute(
                "SELECT codec, image FROM teach_frames WHERE route_id = ? AND seq = ?",
                (route_id, seq),
            )
            .fetchone()
        )
        if row is None:
            raise RecordNotFound(f"no frame {seq} in route {route_id}")
        return decode_image(row[1], row[0])

    def teach_images(self, route_id: int, seqs: Sequence[int]) -> NDArray[np.uint8]:
        """`(K, H, W) uint8` teaching panoramas of frames `seqs` (any order, returned in
        that order), read by primary key a few hundred at a time."""
        want = [int(s) for s in seqs]
        if not want:
            raise ValueError("no teaching frames asked for")
        conn = self._conn()
        unique = sorted(set(want))
        rows = _rows_in(
            conn, "SELECT seq, codec, image FROM teach_frames WHERE route_id = ? AND seq",
            route_id, unique,
        )  # fmt: skip
        found = {int(q): decode_image(b, c) for q, c, b in rows}
        missing = [q for q in unique if q not in found]
        if missing:
            raise RecordNotFound(
                f"route {route_id} has no teaching frames {missing[:5]}"
                + (f" (and {len(missing) - 5} more)" if len(missing) > 5 else "")
            )
        return np.stack([found[q] for q in want])

    # -------------------------------------------------------------- reference sets
    def add_reference_set(
        self,
        route_id: int,
        params: dict[str, Any],
        entries: Sequence[ReferenceEntry],
        images: Iterable[NDArray[np.uint8]],
        *,
        length_m: float,
        codec: str | None = None,
        batch: int = 1024,
    ) -> ReferenceSetRecord:
        """Store a reference selection with its images (one transaction).

        `codec` defaults to the store's lossless codec; reference sets may use a lossy one
        (`server.store.images.CODECS`). `bytes` of the record counts the encoded images.
        `images` (one per entry) may be a generator: they are encoded and inserted `batch`
        at a time, so a long route is written in bounded memory.
        """
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        codec = self.image_codec if codec is None else codec
        total = 0
        count = 0
        with self._tx() as conn:
            if conn.execute("SELECT 1 FROM routes WHERE id = ?", (route_id,)).fetchone() is None:
                raise RecordNotFound(f"no route {route_id}")
            cur = conn.execute(
                "INSERT INTO reference_sets (route_id, created_unix_s, params, count, bytes, "
                "length_m) VALUES (?, ?, ?, ?, 0, ?)",
                (route_id, time.time(), json.dumps(params), len(entries), length_m),
            )
            set_id = int(cur.lastrowid or 0)
            rows: list[tuple[Any, ...]] = []
            for img in images:
                if count >= len(entries):
                    raise ValueError(f"{len(entries)} entries but more images")
                e = entries[count]
                blob = encode_image(img, codec)
                total += len(blob)
                rows.append((set_id, count, e.frame_seq, e.distance_m, int(e.sharp_turn), codec,
                             blob))
                count += 1
                if len(rows) == batch:
                    conn.executemany(_INSERT_REFERENCE, rows)
                    rows = []
            if count != len(entries):
                raise ValueError(f"{len(entries)} entries but {count} images")
            if rows:
                conn.executemany(_INSERT_REFERENCE, rows)
            conn.execute("UPDATE reference_sets SET bytes = ? WHERE id = ?", (total, set_id))
        return self.reference_set(set_id)

    def reference_set(self, set_id: int, *, entries: bool = True) -> ReferenceSetRecord:
        """A reference set; its `entries` too unless `entries=False` (a long route's are
        tens of thousands of objects: `reference_table` has them as arrays)."""
        conn = self._conn()
        row = conn.execute(
            "SELECT id, route_id, created_unix_s, params, count, bytes, length_m "
            "FROM reference_sets WHERE id = ?",
            (set_id,),
        ).fetchone()
        if row is None:
            raise RecordNotFound(f"no reference set {set_id}")
        listed = tuple(
            ReferenceEntry(int(s), float(d), bool(t))
            for s, d, t in conn.execute(
                "SELECT frame_seq, distance_m, sharp_turn FROM reference_frames "
                "WHERE set_id = ? ORDER BY idx",
                (set_id,),
            )
        ) if entries else ()
        return ReferenceSetRecord(
            id=int(row[0]),
            route_id=int(row[1]),
            created_unix_s=float(row[2]),
            params=json.loads(row[3]),
            count=int(row[4]),
            bytes=int(row[5]),
            length_m=float(row[6]),
            entries=listed,
        )

    def reference_table(
        self, set_id: int
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]:
        """The entries of a reference set as arrays, in order: (K,) frame_seq, distance_m
        and sharp_turn (read a few thousand rows at a time)."""
        cursor = self._conn().execute(
            "SELECT frame_seq, distance_m, sharp_turn FROM reference_frames WHERE set_id = ? "
            "ORDER BY idx",
            (set_id,),
        )
        parts = [
            np.array(rows, dtype=np.float64).reshape(-1, 3)
            for rows in iter(lambda: cursor.fetchmany(_FETCH_ROWS), [])
        ]
        if not parts:
            raise RecordNotFound(f"no references in reference set {set_id}")
        table = np.concatenate(parts)
        return table[:, 0].astype(np.int64), table[:, 1].copy(), table[:, 2] != 0

    def latest_reference_set(
        self, route_id: int, *, entries: bool = True
    ) -> ReferenceSetRecord | None:
        row = (
            self._conn()
            .execute(
                "SELECT id FROM reference_sets WHERE route_id = ? ORDER BY id DESC LIMIT 1",
                (route_id,),
            )
            .fetchone()
        )
        return None if row is None else self.reference_set(int(row[0]), entries=entries)

    def reference_images(
        self, set_id: int, lo: int = 0, hi: int | None = None
    ) -> NDArray[np.uint8]:
        """`(K, H, W) uint8` reference panoramas (stored strips) of a set, in order: all of
        them, or those of references lo..hi-1 (one range read on the primary key)."""
        conn = self._conn()
        if hi is None:
            rows = conn.execute(
                "SELECT codec, image FROM reference_frames WHERE set_id = ? AND idx >= ? "
                "ORDER BY idx",
                (set_id, lo),
            ).fetchall()
            if not rows:
                raise RecordNotFound(f"no images for reference set {set_id}")
        else:
            if not 0 <= lo < hi:
                raise ValueError(f"reference range [{lo}, {hi}) is empty or negative")
            rows = conn.execute(
                "SELECT codec, image FROM reference_frames WHERE set_id = ? AND idx >= ? "
                "AND idx < ? ORDER BY idx",
                (set_id, lo, hi),
            ).fetchall()
            if len(rows) != hi - lo:
                raise RecordNotFound(
                    f"reference set {set_id} has no references {lo}..{hi - 1} "
                    f"({len(rows)} of {hi - lo} found)"
                )
        return np.stack([decode_image(b, c) for c, b in rows])

    def reference_images_at(self, set_id: int, indices: Sequence[int]) -> NDArray[np.uint8]:
        """`(K, H, W) uint8` stored strips of the references `indices` (increasing), read
        by primary key a few hundred at a time (a scan over part of a route)."""
        idx = [int(i) for i in indices]
        if not idx:
            raise ValueError("no reference indices given")
        if any(b <= a for a, b in itertools.pairwise(idx)) or idx[0] < 0:
            raise ValueError("reference indices must be increasing and >= 0")
        rows = _rows_in(
            self._conn(), "SELECT codec, image FROM reference_frames WHERE set_id = ? AND idx",
            set_id, idx, " ORDER BY idx",
        )  # fmt: skip
        if len(rows) != len(idx):
            raise RecordNotFound(
                f"reference set {set_id} lacks {len(idx) - len(rows)} of the references asked for"
            )
        return np.stack([decode_image(b, c) for c, b in rows])

    # -------------------------------------------------------------- experiences
    def add_experience(
        self,
        route_id: int,
        reference_set_id: int,
        run_id: int | None,
        entries: Sequence[ExperienceEntry],
        images: Iterable[NDArray[np.uint8]],
        *,
        codec: str | None = None,
        info: dict[str, Any] | None = None,
    ) -> ExperienceRecord:
        """Store an experience with one strip image per entry (one transaction); `count`
        must equal the reference set's, which must belong to `route_id`."""
        codec = self.image_codec if codec is None else codec
        total = 0
        count = 0
        with self._tx() as conn:
            row = conn.execute(
                "SELECT route_id, count FROM reference_sets WHERE id = ?", (reference_set_id,)
            ).fetchone()
            if row is None or int(row[0]) != route_id:
                raise RecordNotFound(f"route {route_id} has no reference set {reference_set_id}")
            if int(row[1]) != len(entries):
                raise ValueError(
                    f"reference set {reference_set_id} has {row[1]} references, the "
                    f"experience {len(entries)}"
                )
            cur = conn.execute(
                "INSERT INTO experiences (route_id, reference_set_id, run_id, created_unix_s, "
                "count, bytes, info) VALUES (?, ?, ?, ?, ?, 0, ?)",
                (route_id, reference_set_id, run_id, time.time(), len(entries),
                 json.dumps(info or {})),
            )  # fmt: skip
            exp_id = int(cur.lastrowid or 0)
            rows: list[tuple[Any, ...]] = []
            for img in images:
                if count >= len(entries):
                    raise ValueError(f"{len(entries)} entries but more images")
                e = entries[count]
                blob = encode_image(img, codec)
                total += len(blob)
                rows.append((exp_id, count, e.sample_seq, e.distance_m, e.offset_rad, codec, blob))
                count += 1
            if count != len(entries):
                raise ValueError(f"{len(entries)} entries but {count} images")
            conn.executemany(_INSERT_EXPERIENCE_FRAME, rows)
            conn.execute("UPDATE experiences SET bytes = ? WHERE id = ?", (total, exp_id))
        return self.experience(exp_id)

    def experience(self, experience_id: int) -> ExperienceRecord:
        row = self._conn().execute(
            _EXPERIENCE_SELECT + " WHERE id = ?", (experience_id,)
        ).fetchone()
        if row is None:
            raise RecordNotFound(f"no experience {experience_id}")
        return _experience_record(row)

    def experiences(
        self, route_id: int, *, reference_set_id: int | None = None
    ) -> list[ExperienceRecord]:
        """A route's experiences in id order (those aligned with one reference set only)."""
        sql, args = _EXPERIENCE_SELECT + " WHERE route_id = ?", [route_id]
        if reference_set_id is not None:
            sql += " AND reference_set_id = ?"
            args.append(reference_set_id)
        rows = self._conn().execute(sql + " ORDER BY id", args).fetchall()
        return [_experience_record(r) for r in rows]

    def kept_as(self, run_id: int) -> int | None:
        """The id of the experience kept from run `run_id`, None if none."""
        row = self._conn().execute(
            "SELECT id FROM experiences WHERE run_id = ? ORDER BY id LIMIT 1", (run_id,)
        ).fetchone()
        return None if row is None else int(row[0])

    def kept_runs(self) -> dict[int, int]:
        """Run id -> the id of the experience kept from that run (every run kept)."""
        rows = self._conn().execute(
            "SELECT run_id, id FROM experiences WHERE run_id IS NOT NULL ORDER BY id DESC"
        ).fetchall()
        return {int(run): int(exp) for run, exp in rows}  # the first kept, as `kept_as`

    def delete_experience(self, experience_id: int) -> None:
        with self._tx() as conn:
            cur = conn.execute("DELETE FROM experiences WHERE id = ?", (experience_id,))
            if cur.rowcount == 0:
                raise RecordNotFound(f"no experience {experience_id}")

    def experience_table(
        self, experience_id: int
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """(K,) sample_seq, distance_m and offset_rad of an experience's references, in order."""
        rows = self._conn().execute(
            "SELECT sample_seq, distance_m, offset_rad FROM experience_frames "
            "WHERE experience_id = ? ORDER BY idx",
            (experience_id,),
        ).fetchall()
        if not rows:
            raise RecordNotFound(f"no references in experience {experience_id}")
        table = np.array(rows, dtype=np.float64).reshape(-1, 3)
        return table[:, 0].astype(np.int64), table[:, 1].copy(), table[:, 2].copy()

    def experience_images(self, experience_id: int, lo: int, hi: int) -> NDArray[np.uint8]:
        """`(hi - lo, H, W) uint8` stored strips of an experience's references lo..hi-1."""
        if not 0 <= lo < hi:
            raise ValueError(f"reference range [{lo}, {hi}) is empty or negative")
        rows = self._conn().execute(
            "SELECT codec, image FROM experience_frames WHERE experience_id = ? AND idx >= ? "
            "AND idx < ? ORDER BY idx",
            (experience_id, lo, hi),
        ).fetchall()
        if len(rows) != hi - lo:
            raise RecordNotFound(
                f"experience {experience_id} has no references {lo}..{hi - 1} "
                f"({len(rows)} of {hi - lo} found)"
            )
        return np.stack([decode_image(b, c) for c, b in rows])

    def experience_images_at(
        self, experience_id: int, indices: Sequence[int]
    ) -> NDArray[np.uint8]:
        """`(K, H, W) uint8` stored strips of an experience's references `indices`
        (increasing)."""
        idx = [int(i) for i in indices]
        if not idx or idx[0] < 0 or any(b <= a for a, b in itertools.pairwise(idx)):
            raise ValueError("reference indices must be non-empty, increasing and >= 0")
        rows = _rows_in(
            self._conn(),
            "SELECT codec, image FROM experience_frames WHERE experience_id = ? AND idx",
            experience_id, idx, " ORDER BY idx",
        )  # fmt: skip
        if len(rows) != len(idx):
            raise RecordNotFound(
                f"experience {experience_id} lacks {len(idx) - len(rows)} of the references "
                "asked for"
            )
        return np.stack([decode_image(b, c) for c, b in rows])

    def run_sample_images(self, run_id: int, seqs: Sequence[int]) -> NDArray[np.uint8]:
        """`(K, H, W) uint8` recorded panoramas of run steps `seqs` (any order, returned in
        that order), read by primary key a few hundred at a time."""
        want = [int(s) for s in seqs]
        if not want:
            raise ValueError("no run steps asked for")
        unique = sorted(set(want))
        rows = _rows_in(
            self._conn(), "SELECT seq, codec, image FROM run_samples WHERE run_id = ? AND seq",
            run_id, unique,
        )  # fmt: skip
        found = {int(q): decode_image(b, c) for q, c, b in rows}
        missing = [q for q in unique if q not in found]
        if missing:
            raise RecordNotFound(f"run {run_id} has no recorded steps {missing[:5]}")
        return np.stack([found[q] for q in want])

    # -------------------------------------------------------------- runs
    def create_run(
        self,
        route_id: int,
        reference_set_id: int,
        *,
        method: str,
        params: dict[str, Any],
        condition: str | None = None,
        info: dict[str, Any] | None = None,
    ) -> int:
        with self._tx() as conn:
            cur = conn.execute(
                "INSERT INTO runs (route_id, reference_set_id, method, state, started_unix_s, "
                "condition, params, info) VALUES (?, ?, ?, 'running', ?, ?, ?, ?)",
                (
                    route_id,
                    reference_set_id,
                    method,
                    time.time(),
                    condition,
                    json.dumps(params),
                    json.dumps(info or {}),
                ),
            )
            return int(cur.lastrowid or 0)

    def add_run_sample(self, run_id: int, sample: RunSample) -> None:
        """Append one navigation step (one durable transaction)."""
        blob = encode_image(sample.panorama, self.image_codec)
        truth = sample.truth
        with self._tx() as conn:
            conn.execute(
                "INSERT INTO run_samples (run_id, seq, t_s, odo_left_m, odo_right_m, "
                "odo_dtheta_rad, x_m, y_m, theta_rad, truth_x_m, truth_y_m, truth_theta_rad, "
                "cmd_v_mps, cmd_omega_radps, sent_v_mps, sent_omega_radps, progress, "
                "distance_m, localisation_ok, at_end, diagnostics, codec, image) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    run_id,
                    sample.seq,
                    sample.t_s,
                    sample.odo_left_m,
                    sample.odo_right_m,
                    sample.odo_dtheta_rad,
                    sample.x_m,
                    sample.y_m,
                    sample.theta_rad,
                    None if truth is None else truth.x_m,
                    None if truth is None else truth.y_m,
                    None if truth is None else truth.theta_rad,
                    sample.cmd_v_mps,
                    sample.cmd_omega_radps,
                    sample.sent_v_mps,
                    sample.sent_omega_radps,
                    sample.progress,
                    sample.distance_m,
                    int(sample.localisation_ok),
                    int(sample.at_end),
                    json.dumps(sample.diagnostics, default=_json_default),
                    self.image_codec,
                    blob,
                ),
            )
            conn.execute(
                "UPDATE runs SET frames = frames + 1, progress = ? WHERE id = ?",
                (sample.progress, run_id),
            )

    def finish_run(
        self,
        run_id: int,
        *,
        state: str,
        stop_code: str | None,
        stop_reason: str | None,
        metrics: dict[str, Any] | None = None,
    ) -> RunRecord:
        if state not in ("completed", "stopped"):
            raise ValueError(f"a finished run is 'completed' or 'stopped', got {state!r}")
        with self._tx() as conn:
            cur = conn.execute(
                "UPDATE runs SET state = ?, stop_code = ?, stop_reason = ?, metrics = ?, "
                "ended_unix_s = ? WHERE id = ?",
                (
                    state,
                    stop_code,
                    stop_reason,
                    json.dumps(metrics or {}, default=_json_default),
                    time.time(),
                    run_id,
                ),
            )
            if cur.rowcount == 0:
                raise RecordNotFound(f"no run {run_id}")
        return self.run(run_id)

    def set_run_metrics(self, run_id: int, metrics: dict[str, Any]) -> None:
        with self._tx() as conn:
            conn.execute(
                "UPDATE runs SET metrics = ? WHERE id = ?",
                (json.dumps(metrics, default=_json_default), run_id),
            )

    def update_run_info(self, run_id: int, changes: dict[str, Any]) -> None:
        """Merge `changes` into a run's `info` (what became known after it started, e.g.
        the heading after a turn on the spot)."""
        with self._tx() as conn:
            row = conn.execute("SELECT info FROM runs WHERE id = ?", (run_id,)).fetchone()
            if row is None:
                raise RecordNotFound(f"no run {run_id}")
            info = {**json.loads(row[0]), **changes}
            conn.execute(
                "UPDATE runs SET info = ? WHERE id = ?",
                (json.dumps(info, default=_json_default), run_id),
            )

    def drop_run_samples(self, run_id: int) -> int:
        """Delete a finished run's recorded steps (frames, diagnostics); keep the run record.

        The run's `info` gains ``"samples_dropped": n`` so readers can tell an emptied run
        from one that recorded nothing. Returns the number of steps deleted. The freed pages
        are reused by later writes; `vacuum` returns them to the file system.
        """
        with self._tx() as conn:
            row = conn.execute("SELECT state, info FROM runs WHERE id = ?", (run_id,)).fetchone()
            if row is None:
                raise RecordNotFound(f"no run {run_id}")
            if row[0] == "running":
                raise ValueError(f"run {run_id} is still running")
            n = conn.execute("DELETE FROM run_samples WHERE run_id = ?", (run_id,)).rowcount
            info = json.loads(row[1])
            info["samples_dropped"] = int(info.get("samples_dropped", 0)) + n
            conn.execute("UPDATE runs SET info = ? WHERE id = ?", (json.dumps(info), run_id))
        return n

    def vacuum(self) -> None:
        """Rebuild the database file without its free pages (SQLite ``VACUUM``) and fold the
        write-ahead log into it, so the file's size is what the data needs."""
        conn = self._conn()
        conn.execute("VACUUM")
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")

    def run(self, run_id: int) -> RunRecord:
        row = self._conn().execute(_RUN_SELECT + " WHERE id = ?", (run_id,)).fetchone()
        if row is None:
            raise RecordNotFound(f"no run {run_id}")
        return _run_record(row)

    def runs(self, route_id: int | None = None) -> list[RunRecord]:
        if route_id is None:
            rows = self._conn().execute(_RUN_SELECT + " ORDER BY id").fetchall()
        else:
            rows = (
                self._conn()
                .execute(_RUN_SELECT + " WHERE route_id = ? ORDER BY id", (route_id,))
                .fetchall()
            )
        return [_run_record(r) for r in rows]

    def run_samples(self, run_id: int, *, images: bool = True) -> list[RunSample]:
        """Every recorded step of a run, in order."""
        self.run(run_id)
        rows = (
            self._conn()
            .execute(
                "SELECT seq, t_s, odo_left_m, odo_right_m, odo_dtheta_rad, x_m, y_m, theta_rad, "
                "truth_x_m, truth_y_m, truth_theta_rad, cmd_v_mps, cmd_omega_radps, sent_v_mps, "
                "sent_omega_radps, progress, distance_m, localisation_ok, at_end, diagnostics, "
                "codec, " + ("image" if images else "NULL") + " FROM run_samples WHERE run_id = ? "
                "ORDER BY seq",
                (run_id,),
            )
            .fetchall()
        )
        empty = np.zeros((0, 0), dtype=np.uint8)
        out = []
        for r in rows:
            truth = None if r[8] is None else Pose2D(float(r[8]), float(r[9]), float(r[10]))
            out.append(
                RunSample(
                    seq=int(r[0]),
                    t_s=float(r[1]),
                    panorama=decode_image(r[21], r[20]) if images else empty,
                    odo_left_m=float(r[2]),
                    odo_right_m=float(r[3]),
                    odo_dtheta_rad=float(r[4]),
                    x_m=float(r[5]),
                    y_m=float(r[6]),
                    theta_rad=float(r[7]),
                    truth=truth,
                    cmd_v_mps=float(r[11]),
                    cmd_omega_radps=float(r[12]),
                    sent_v_mps=float(r[13]),
                    sent_omega_radps=float(r[14]),
                    progress=float(r[15]),
                    distance_m=float(r[16]),
                    localisation_ok=bool(r[17]),
                    at_end=bool(r[18]),
                    diagnostics=json.loads(r[19]),
                )
            )
        return out

    def integrity_check(self) -> str:
        """SQLite's ``PRAGMA integrity_check`` result (``"ok"`` when healthy)."""
        return str(self._conn().execute("PRAGMA integrity_check").fetchone()[0])


_INSERT_TEACH_FRAME = (
    "INSERT INTO teach_frames (route_id, seq, stamp_s, x_m, y_m, theta_rad, left_m, right_m, "
    "truth_x_m, truth_y_m, truth_theta_rad, codec, image) "
    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
)

#: Primary keys per ``IN (...)`` list (well under SQLite's parameter limit).
_IN_LIST = 500

def _rows_in(
    conn: sqlite3.Connection, select: str, owner_id: int, keys: Sequence[int], tail: str = ""
) -> list[Any]:
    """The rows of `select` (ending in the key column, its first parameter `owner_id`) with
    ``IN (keys)``, `_IN_LIST` keys a query (increasing keys stay in order), `tail` after
    each list (e.g. an ORDER BY)."""
    rows: list[Any] = []
    for k in range(0, len(keys), _IN_LIST):
        part = keys[k : k + _IN_LIST]
        sql = f"{select} IN ({', '.join('?' * len(part))}){tail}"
        rows.extend(conn.execute(sql, (owner_id, *part)).fetchall())
    return rows


#: Rows fetched at a time where a query may return many (bounded memory for long routes).
_FETCH_ROWS = 4096

_INSERT_REFERENCE = (
    "INSERT INTO reference_frames (set_id, idx, frame_seq, distance_m, sharp_turn, codec, image) "
    "VALUES (?, ?, ?, ?, ?, ?, ?)"
)

_INSERT_EXPERIENCE_FRAME = (
    "INSERT INTO experience_frames (experience_id, idx, sample_seq, distance_m, offset_rad, "
    "codec, image) VALUES (?, ?, ?, ?, ?, ?, ?)"
)

_EXPERIENCE_SELECT = (
    "SELECT id, route_id, reference_set_id, run_id, created_unix_s, count, bytes, info "
    "FROM experiences"
)


def _experience_record(row: Sequence[Any]) -> ExperienceRecord:
    return ExperienceRecord(
        id=int(row[0]),
        route_id=int(row[1]),
        reference_set_id=int(row[2]),
        run_id=None if row[3] is None else int(row[3]),
        created_unix_s=float(row[4]),
        count=int(row[5]),
        bytes=int(row[6]),
        info=json.loads(row[7]),
    )


_RUN_SELECT = (
    "SELECT id, route_id, reference_set_id, method, state, started_unix_s, ended_unix_s, "
    "progress, frames, stop_code, stop_reason, condition, params, metrics, info FROM runs"
)


def _route_record(row: Sequence[Any]) -> RouteRecord:
    return RouteRecord(
        id=int(row[0]),
        name=str(row[1]),
        created_unix_s=float(row[2]),
        complete=bool(row[3]),
        frames=int(row[4]),
        length_m=float(row[5]),
        world=row[6],
        condition=row[7],
        info=json.loads(row[8]),
    )


def _run_record(row: Sequence[Any]) -> RunRecord:
    return RunRecord(
        id=int(row[0]),
        route_id=int(row[1]),
        reference_set_id=int(row[2]),
        method=str(row[3]),
        state=str(row[4]),
        started_unix_s=float(row[5]),
        ended_unix_s=None if row[6] is None else float(row[6]),
        progress=float(row[7]),
        frames=int(row[8]),
        stop_code=row[9],
        stop_reason=row[10],
        condition=row[11],
        params=json.loads(row[12]),
        metrics=json.loads(row[13]),
        info=json.loads(row[14]),
    )


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not name.strip():
        raise ValueError("a route name must be a non-empty string")
    if len(name) > 200:
        raise ValueError("a route name must be at most 200 characters")
    return name.strip()


def _json_default(value: Any) -> Any:
    """JSON for numpy scalars/arrays and tuples inside diagnostics and metrics."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
