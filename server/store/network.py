"""The network tables of the route database (schema version 3): places, junctions, missions.

`NetworkTables(store)` reads and writes them over the store's connections and transactions.
Every row stands on routes (`ON DELETE CASCADE`); a junction the operator removed keeps its
row with `removed_unix_s` set, so that a re-scan does not find it again, and is listed no more.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from server.store.db import RecordNotFound, RouteStore, StoreError

JunctionSource = Literal["teach", "scan", "operator"]
LegDirection = Literal["forward", "reverse"]


@dataclass(frozen=True, slots=True)
class PlaceRecord:
    """A named point `distance_m` (m) along route `route_id`."""

    id: int
    name: str
    route_id: int
    distance_m: float
    created_unix_s: float


@dataclass(frozen=True, slots=True)
class JunctionRecord:
    """(route_a at distance_a_m) is the same place as (route_b at distance_b_m).

    `relative_heading_deg`: route A's direction of travel there minus route B's (deg, CCW
    positive); `confidence`: the localisation's margin (score, 0..1).
    """

    id: int
    route_a: int
    distance_a_m: float
    route_b: int
    distance_b_m: float
    relative_heading_deg: float
    confidence: float
    source: JunctionSource
    created_unix_s: float
    removed: bool = False


@dataclass(frozen=True, slots=True)
class LegRecord:
    """One leg of a mission: route `route_id` from `from_m` to `to_m` (m)."""

    route_id: int
    from_m: float
    to_m: float
    direction: LegDirection
    run_id: int | None = None
    state: str = "pending"


@dataclass(frozen=True, slots=True)
class MissionRecord:
    """A mission: its goal, plan (legs), state and metrics."""

    id: int
    state: str
    method: str
    goal_place_id: int | None
    goal_route_id: int
    goal_distance_m: float
    created_unix_s: float
    leg: int
    progress: float
    stop_reason: str | None
    metrics: dict[str, Any]
    info: dict[str, Any]
    legs: tuple[LegRecord, ...]


_PLACE = "SELECT id, name, route_id, distance_m, created_unix_s FROM places"
_JUNCTION = (
    "SELECT id, route_a, distance_a_m, route_b, distance_b_m, relative_heading_deg, "
    "confidence, source, created_unix_s, removed_unix_s IS NOT NULL FROM junctions"
)
_MISSION = (
    "SELECT id, state, method, goal_place_id, goal_route_id, goal_distance_m, "
    "created_unix_s, leg, progress, stop_reason, metrics, info FROM missions"
)


class NetworkTables:
    """Places, junctions and missions of `store` (see the module docstring)."""

    def __init__(self, store: RouteStore) -> None:
        self.store = store

    # ------------------------------------------------------------------ places
    def add_place(self, name: str, route_id: int, distance_m: float) -> PlaceRecord:
        """A new place; `RecordNotFound` when the route does not exist."""
        with self.store._tx() as conn:
            _require_route(conn, route_id)
            cur = conn.execute(
                "INSERT INTO places (name, route_id, distance_m, created_unix_s) "
                "VALUES (?, ?, ?, ?)",
                (name, route_id, float(distance_m), time.time()),
            )
            place_id = int(cur.lastrowid or 0)
        return self.place(place_id)

    def place(self, place_id: int) -> PlaceRecord:
        row = self.store._conn().execute(_PLACE + " WHERE id = ?", (place_id,)).fetchone()
        if row is None:
            raise RecordNotFound(f"no place {place_id}")
        return _place(row)

    def places(self) -> list[PlaceRecord]:
        return [_place(r) for r in self.store._conn().execute(_PLACE + " ORDER BY id")]

    def delete_place(self, place_id: int) -> None:
        with self.store._tx() as conn:
            if conn.execute("DELETE FROM places WHERE id = ?", (place_id,)).rowcount == 0:
                raise RecordNotFound(f"no place {place_id}")

    # ------------------------------------------------------------------ junctions
    def add_junction(
        self,
        route_a: int,
        distance_a_m: float,
        route_b: int,
        distance_b_m: float,
        *,
        relative_heading_deg: float,
        confidence: float,
        source: JunctionSource,
    ) -> JunctionRecord:
        """A new junction; `StoreError` when A is B, `RecordNotFound` for a missing route."""
        if route_a == route_b:
            raise StoreError("a junction joins two different routes")
        with self.store._tx() as conn:
            for route_id in (route_a, route_b):
                _require_route(conn, route_id)
            cur = conn.execute(
                "INSERT INTO junctions (route_a, distance_a_m, route_b, distance_b_m, "
                "relative_heading_deg, confidence, source, created_unix_s) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    route_a, float(distance_a_m), route_b, float(distance_b_m),
                    float(relative_heading_deg), float(confidence), source, time.time(),
                ),
            )  # fmt: skip
            junction_id = int(cur.lastrowid or 0)
        return self.junction(junction_id)

    def junction(self, junction_id: int) -> JunctionRecord:
        row = self.store._conn().execute(_JUNCTION + " WHERE id = ?", (junction_id,)).fetchone()
        if row is None or row[9]:
            raise RecordNotFound(f"no junction {junction_id}")
        return _junction(row)

    def junctions(self, *, removed: bool = False) -> list[JunctionRecord]:
        """The junctions in use (with `removed`, also those the operator removed)."""
        where = "" if removed else " WHERE removed_unix_s IS NULL"
        return [
            _junction(r) for r in self.store._conn().execute(_JUNCTION + where + " ORDER BY id")
        ]

    def remove_junction(self, junction_id: int) -> None:
        """The operator says it is wrong: listed no more, and never found again."""
        with self.store._tx() as conn:
            cur = conn.execute(
                "UPDATE junctions SET removed_unix_s = ? WHERE id = ? AND removed_unix_s IS NULL",
                (time.time(), junction_id),
            )
            if cur.rowcount == 0:
                raise RecordNotFound(f"no junction {junction_id}")

    def replace_found_junctions(
        self, route_ids: Iterable[int], found: Sequence[JunctionRecord]
    ) -> list[JunctionRecord]:
        """Drop the junctions found automatically (not by the operator, not removed) that
        touch any of `route_ids`, and store `found` instead (their ids are ignored), in one
        transaction. Returns the stored ones."""
        ids = sorted(set(route_ids))
        marks = ",".join("?" * len(ids))
        now = time.time()
        new_ids: list[int] = []
        with self.store._tx() as conn:
            if ids:
                conn.execute(
                    f"DELETE FROM junctions WHERE source <> 'operator' AND removed_unix_s IS "
                    f"NULL AND (route_a IN ({marks}) OR route_b IN ({marks}))",
                    (*ids, *ids),
                )
            for j in found:
                cur = conn.execute(
                    "INSERT INTO junctions (route_a, distance_a_m, route_b, distance_b_m, "
                    "relative_heading_deg, confidence, source, created_unix_s) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        j.route_a, j.distance_a_m, j.route_b, j.distance_b_m,
                        j.relative_heading_deg, j.confidence, j.source, now,
                    ),
                )  # fmt: skip
                new_ids.append(int(cur.lastrowid or 0))
        return [self.junction(i) for i in new_ids]

    # ------------------------------------------------------------------ missions
    def create_mission(
        self,
        *,
        state: str,
        method: str,
        goal_route_id: int,
        goal_distance_m: float,
        legs: Sequence[LegRecord],
        goal_place_id: int | None = None,
        info: dict[str, Any] | None = None,
    ) -> MissionRecord:
        """A new mission with its legs (in order)."""
        with self.store._tx() as conn:
            _require_route(conn, goal_route_id)
            cur = conn.execute(
                "INSERT INTO missions (state, method, goal_place_id, goal_route_id, "
                "goal_distance_m, created_unix_s, info) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (
                    state, method, goal_place_id, goal_route_id, float(goal_distance_m),
                    time.time(), json.dumps(info or {}),
                ),
            )  # fmt: skip
            mission_id = int(cur.lastrowid or 0)
            conn.executemany(
                "INSERT INTO mission_legs (mission_id, idx, route_id, from_m, to_m, direction, "
                "run_id, state) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [
                    (mission_id, i, g.route_id, g.from_m, g.to_m, g.direction, g.run_id, g.state)
                    for i, g in enumerate(legs)
                ],
            )
        return self.mission(mission_id)

    def update_mission(
        self,
        mission_id: int,
        *,
        state: str,
        leg: int,
        progress: float,
        stop_reason: str | None = None,
        metrics: dict[str, Any] | None = None,
        legs: Sequence[tuple[int | None, str]] = (),
        ended: bool = False,
    ) -> None:
        """Record where mission `mission_id` is: its state, leg and progress, and per leg
        (in order, as many as given) its run and state."""
        with self.store._tx() as conn:
            cur = conn.execute(
                "UPDATE missions SET state = ?, leg = ?, progress = ?, stop_reason = ?, "
                "metrics = ?, ended_unix_s = CASE WHEN ? THEN ? ELSE ended_unix_s END "
                "WHERE id = ?",
                (
                    state, int(leg), float(progress), stop_reason, json.dumps(metrics or {}),
                    bool(ended), time.time(), mission_id,
                ),
            )  # fmt: skip
            if cur.rowcount == 0:
                raise RecordNotFound(f"no mission {mission_id}")
            conn.executemany(
                "UPDATE mission_legs SET run_id = ?, state = ? WHERE mission_id = ? AND idx = ?",
                [(run, st, mission_id, i) for i, (run, st) in enumerate(legs)],
            )

    def mission(self, mission_id: int) -> MissionRecord:
        conn = self.store._conn()
        row = conn.execute(_MISSION + " WHERE id = ?", (mission_id,)).fetchone()
        if row is None:
            raise RecordNotFound(f"no mission {mission_id}")
        legs = tuple(
            LegRecord(int(r), float(a), float(b), d, None if run is None else int(run), str(st))
            for r, a, b, d, run, st in conn.execute(
                "SELECT route_id, from_m, to_m, direction, run_id, state FROM mission_legs "
                "WHERE mission_id = ? ORDER BY idx",
                (mission_id,),
            )
        )
        return MissionRecord(
            id=int(row[0]), state=str(row[1]), method=str(row[2]),
            goal_place_id=None if row[3] is None else int(row[3]), goal_route_id=int(row[4]),
            goal_distance_m=float(row[5]), created_unix_s=float(row[6]), leg=int(row[7]),
            progress=float(row[8]), stop_reason=row[9], metrics=json.loads(row[10]),
            info=json.loads(row[11]), legs=legs,
        )  # fmt: skip

    def missions(self) -> list[MissionRecord]:
        ids = [int(i) for (i,) in self.store._conn().execute("SELECT id FROM missions ORDER BY id")]
        return [self.mission(i) for i in ids]


def _require_route(conn: Any, route_id: int) -> None:
    if conn.execute("SELECT 1 FROM routes WHERE id = ?", (route_id,)).fetchone() is None:
        raise RecordNotFound(f"no route {route_id}")


def _place(row: Sequence[Any]) -> PlaceRecord:
    return PlaceRecord(int(row[0]), str(row[1]), int(row[2]), float(row[3]), float(row[4]))


def _junction(row: Sequence[Any]) -> JunctionRecord:
    return JunctionRecord(
        id=int(row[0]), route_a=int(row[1]), distance_a_m=float(row[2]), route_b=int(row[3]),
        distance_b_m=float(row[4]), relative_heading_deg=float(row[5]),
        confidence=float(row[6]), source=row[7], created_unix_s=float(row[8]),
        removed=bool(row[9]),
    )  # fmt: skip
