"""Schema version 3: places, junctions and missions; a version-2 database migrates; deleting
a route takes its places, junctions and missions and says which."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from server.store import SCHEMA_VERSION, RecordNotFound, RouteStore, StoreError
from server.store.network import LegRecord, NetworkTables


def _version_2_database(path: Path) -> None:
    from server.store.db import _SCHEMA_V1, _migrate_1_to_2

    conn = sqlite3.connect(path, isolation_level=None)
    conn.executescript("BEGIN;" + _SCHEMA_V1 + "PRAGMA user_version = 1; COMMIT;")
    _migrate_1_to_2(conn)
    conn.executescript(
        """
        INSERT INTO routes (id, name, created_unix_s, complete, length_m) VALUES
            (4, 'north', 1.0, 1, 20.0), (9, 'south', 2.0, 1, 30.0);
        """
    )
    assert conn.execute("PRAGMA user_version").fetchone()[0] == 2
    conn.close()


def test_a_version_2_database_migrates_to_3_keeping_routes(tmp_path: Path) -> None:
    _version_2_database(tmp_path / "retrace.sqlite")
    with RouteStore.open_in(tmp_path) as store:
        assert store.schema_version == SCHEMA_VERSION >= 3  # and on (4: experiences)
        assert [r.name for r in store.routes()] == ["north", "south"]
        net = NetworkTables(store)
        place = net.add_place("gate", 4, 12.5)
        assert net.places() == [place] and place.distance_m == 12.5
        junction = net.add_junction(
            4, 3.0, 9, 17.0, relative_heading_deg=90.0, confidence=0.3, source="scan"
        )
        assert net.junctions() == [junction]
        assert store.integrity_check() == "ok"


def test_deleting_a_route_takes_its_places_junctions_and_missions(tmp_path: Path) -> None:
    with RouteStore.open_in(tmp_path) as store:
        a, b, c = (store.create_route(n) for n in ("a", "b", "c"))
        net = NetworkTables(store)
        on_a = net.add_place("door", a, 1.0)
        on_b = net.add_place("bench", b, 2.0)
        j_ab = net.add_junction(a, 5.0, b, 0.0, relative_heading_deg=0.0, confidence=0.2,
                                source="teach")
        j_bc = net.add_junction(b, 7.0, c, 1.0, relative_heading_deg=180.0, confidence=0.2,
                                source="operator")
        over_a = net.create_mission(
            state="planned", method="zk", goal_route_id=b, goal_distance_m=2.0,
            legs=[LegRecord(a, 0.0, 5.0, "forward"), LegRecord(b, 0.0, 2.0, "forward")],
        )
        only_b = net.create_mission(
            state="planned", method="zk", goal_route_id=b, goal_distance_m=6.0,
            legs=[LegRecord(b, 2.0, 6.0, "forward")],
        )
        gone = store.delete_route(a)
        assert gone.places == ((on_a.id, "door"),)
        assert gone.junctions == (j_ab.id,) and gone.missions == (over_a.id,)
        assert net.places() == [on_b] and net.junctions() == [j_bc]
        assert [m.id for m in net.missions()] == [only_b.id]
        assert net.mission(only_b.id).legs == (LegRecord(b, 2.0, 6.0, "forward"),)


def test_a_removed_junction_is_kept_as_removed_and_not_replaced_by_a_scan(
    tmp_path: Path,
) -> None:
    with RouteStore.open_in(tmp_path) as store:
        a, b = store.create_route("a"), store.create_route("b")
        net = NetworkTables(store)
        wrong = net.add_junction(a, 1.0, b, 1.0, relative_heading_deg=0.0, confidence=0.1,
                                 source="scan")
        kept = net.add_junction(a, 9.0, b, 9.0, relative_heading_deg=0.0, confidence=0.1,
                                source="operator")
        net.remove_junction(wrong.id)
        with pytest.raises(RecordNotFound):
            net.remove_junction(wrong.id)
        with pytest.raises(RecordNotFound):
            net.junction(wrong.id)
        assert [j.id for j in net.junctions(removed=True)] == [wrong.id, kept.id]
        found = net.add_junction(a, 4.0, b, 4.0, relative_heading_deg=0.0, confidence=0.1,
                                 source="scan")
        stored = net.replace_found_junctions([a], [found])
        # the old automatic one is replaced, the operator's and the removed one stay
        assert [j.distance_a_m for j in net.junctions()] == [9.0, 4.0]
        assert stored[0].id != found.id
        assert net.junctions(removed=True)[0].removed


def test_bad_network_rows_are_refused(tmp_path: Path) -> None:
    with RouteStore.open_in(tmp_path) as store:
        a = store.create_route("a")
        net = NetworkTables(store)
        with pytest.raises(RecordNotFound):
            net.add_place("nowhere", a + 1, 0.0)
        with pytest.raises(StoreError):
            net.add_junction(a, 0.0, a, 1.0, relative_heading_deg=0.0, confidence=0.0,
                             source="scan")
        with pytest.raises(RecordNotFound):
            net.delete_place(5)
        with pytest.raises(RecordNotFound):
            net.mission(3)
