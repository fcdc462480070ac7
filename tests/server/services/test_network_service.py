"""`NetworkService` and `JunctionService` on a real store (no simulator): places on stored
routes, scans that wait while a run is active, plans between stored routes joined by an
operator's junction, junctions held to the map."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from core.params import NavParams
from server.api.network_schemas import MapPublic
from server.services.errors import Conflict, InvalidRequest, NotFound
from server.services.junctions import JunctionService
from server.services.network import NetworkService
from server.services.network_data import NetworkData
from server.store import RouteStore, TeachFrame
from server.store.network import JunctionRecord


def _panorama() -> np.ndarray:
    raise AssertionError("no camera image is needed here")


def services(
    store: RouteStore, busy: Callable[[], bool] = lambda: False
) -> tuple[NetworkService, JunctionService]:
    """The network's two parts on `store`, sharing one `NetworkData` as in the runtime."""
    data = NetworkData(store, NavParams())
    return NetworkService(data, recent_panorama=_panorama), JunctionService(data, busy=busy)


@pytest.fixture
def store(tmp_path: Path) -> Iterator[RouteStore]:
    with RouteStore.open_in(tmp_path) as s:
        yield s


def straight_route(store: RouteStore, name: str, length_m: float, *, complete: bool = True) -> int:
    """A route taught straight along +x: frames every 0.5 m (wheels = odometry)."""
    route_id = store.create_route(name)
    pano = np.zeros((70, 360), np.uint8)
    for i, x in enumerate(np.arange(0.0, length_m + 1e-9, 0.5)):
        store.add_teach_frame(route_id, TeachFrame(0.1 * i, float(x), 0.0, 0.0, float(x),
                                                   float(x), pano))  # fmt: skip
    if complete:
        store.finish_route(route_id)
    return route_id


def test_places_must_lie_on_a_complete_route(store: RouteStore) -> None:
    net, _ = services(store)
    done = straight_route(store, "done", 10.0)
    half = straight_route(store, "half", 4.0, complete=False)
    assert net.add_place(" gate ", done, 10.0).name == "gate"
    with pytest.raises(InvalidRequest, match="between 0 and"):
        net.add_place("far", done, 10.5)
    with pytest.raises(Conflict, match="incomplete"):
        net.add_place("x", half, 1.0)
    with pytest.raises(NotFound):
        net.add_place("x", 99, 1.0)
    with pytest.raises(InvalidRequest, match="non-empty"):
        net.add_place("  ", done, 1.0)


def test_a_plan_crosses_an_operators_junction(store: RouteStore) -> None:
    net, _ = services(store)
    a, b = straight_route(store, "a", 20.0), straight_route(store, "b", 10.0)
    net.tables.add_junction(a, 20.0, b, 0.0, relative_heading_deg=0.0, confidence=1.0,
                            source="operator")  # fmt: skip
    goal = net.add_place("shop", b, 6.0)
    planned = net.plan(goal_place_id=goal.id, start=(a, 5.0, "forward"))
    assert [(g.route_id, g.from_m, g.to_m) for g in planned.plan.legs] == [
        (a, 5.0, 20.0), (b, 0.0, 6.0)
    ]
    assert planned.plan.cost_m == pytest.approx(21.0)
    lone = straight_route(store, "lone", 5.0)
    with pytest.raises(Conflict, match="not joined"):
        net.plan(goal=(lone, 1.0), start=(a, 0.0, None))
    by_id = {n.id: n for n in net.network().nodes}  # b chained after a: 20 m further east
    assert (by_id[f"place:{goal.id}"].x_m, by_id[f"place:{goal.id}"].y_m) == pytest.approx(
        (26.0, 0.0)
    )


def test_a_queued_scan_waits_while_a_run_is_active(store: RouteStore) -> None:
    running = [True]
    _, junctions = services(store, busy=lambda: running[0])
    route_id = straight_route(store, "r", 3.0)
    junctions.scan_later(route_id)
    time.sleep(0.3)
    assert junctions.scanning and not junctions.wait_scans(0.2)
    running[0] = False
    assert junctions.wait_scans(10.0) and not junctions.scanning
    junctions.close()


def test_a_scan_leaves_out_a_junction_the_map_cannot_hold(store: RouteStore) -> None:
    """Routes a, b, c all taught straight east, each in its own frame. With the operator's
    a at 20 m = b at 0 m, a scan of c that finds c at 0 m = b at 10 m (c continues b: a at
    30 m on the map) and c at 5 m = a at 5 m (35 m against 5 m on the map) keeps the first
    and leaves out the second, saying how far apart its ends lie; `GET /api/map` lists it."""
    net, junctions = services(store)
    a, b, c = (straight_route(store, n, 20.0) for n in "abc")
    net.tables.add_junction(a, 20.0, b, 0.0, relative_heading_deg=0.0, confidence=1.0,
                            source="operator")  # fmt: skip
    found = [
        JunctionRecord(0, c, 0.0, b, 10.0, 0.0, 0.5, "scan", 0.0),
        JunctionRecord(0, c, 5.0, a, 5.0, 0.0, 0.3, "scan", 0.0),
    ]
    held = junctions.held_by_map(c, found)
    assert [(j.route_b, j.distance_b_m) for j in held] == [(b, 10.0)]
    (left_out,) = junctions.rejected
    assert (left_out.junction.route_a, left_out.junction.route_b) == (c, a)
    assert left_out.residual_m == pytest.approx(30.0, abs=0.3)
    assert left_out.allowed_m < 5.0
    public = MapPublic.from_network(net.network(), False, junctions.rejected)
    assert public.rejected_junctions[0].residual_m == pytest.approx(30.0, abs=0.3)
    junctions.held_by_map(c, found[:1])  # the next scan of c replaces what it left out
    assert junctions.rejected == []
    junctions.held_by_map(c, found)
    joined = junctions.add(a, 5.2, c, 4.9, 0.0, force=True)  # the operator joins it anyway
    assert junctions.rejected == []
    junctions.remove(joined.id)  # ... and then removes it as wrong: not left out again
    assert junctions.rejected == []
    junctions.add(a, 5.2, c, 4.9, 0.0, force=True)  # joined again, for what follows
    # one the operator's junctions contradict (c at 15 m lies at a's 15.3 m, b's 0 m at 20 m)
    contradicted = JunctionRecord(0, c, 15.0, b, 0.0, 0.0, 0.3, "scan", 0.0)
    assert junctions.held_by_map(c, [contradicted]) == []
    assert len(junctions.rejected) == 1
    store.delete_route(c)  # a deleted route's left-out junctions go with it
    assert junctions.rejected == []


def test_an_operators_junction_is_held_to_the_map_unless_forced(store: RouteStore) -> None:
    """The operator's junctions are trusted, but one the map cannot hold (c at 5 m = a at
    5 m, where b's junctions put c 30 m further east) is refused with the distance, and
    taken when forced; joining two routes where they are joined already is refused."""
    _, junctions = services(store)
    a, b, c = (straight_route(store, n, 20.0) for n in "abc")
    first = junctions.add(a, 20.0, b, 0.0, 0.0)
    assert first.source == "operator" and first.confidence == 1.0
    with pytest.raises(Conflict, match=f"joined there already \\(junction {first.id}\\)"):
        junctions.add(b, 0.5, a, 19.0, 0.0)  # the same place, given the other way round
    junctions.add(b, 10.0, c, 0.0, 0.0)
    with pytest.raises(Conflict, match=r"lie 30\.0 m apart \(at most [0-9.]+ m\).*force"):
        junctions.add(c, 5.0, a, 5.0, 0.0)
    forced = junctions.add(c, 5.0, a, 5.0, 0.0, force=True)
    assert forced.id in [j.id for j in junctions.in_force()]
    with pytest.raises(InvalidRequest, match="two different routes"):
        junctions.add(a, 1.0, a, 5.0, 0.0)
