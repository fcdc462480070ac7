"""The network endpoints against the real Runtime on the simulator (TestClient, no mocks):
places, junctions, the map, mission plans, and what a route's deletion takes with it."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.config import ServerSettings, Settings
from server.eval.scripted import drive_polyline
from server.hardware import build_sim, hardware_from_sim
from tests.conftest import TEST_CLIENT_HOST


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    os.environ.pop("RETRACE_CONFIG", None)
    data: Path = tmp_path_factory.mktemp("network_api") / "routes_db"
    settings = Settings(
        hardware="sim", routes_db=data, server=ServerSettings(allowed_hosts=[TEST_CLIENT_HOST])
    )
    # the console's simulator (the settings' world and realism) as fast as it computes:
    # simulated time is held while a frame is handled
    sim = build_sim(settings, time_scale=50.0)
    with TestClient(create_app(settings, hardware=hardware_from_sim(sim))) as test_client:
        yield test_client


def _runtime(client: TestClient) -> Any:
    return client.app.state.runtime  # type: ignore[attr-defined]


def test_with_no_routes_the_map_is_empty_and_here_is_refused_with_a_hint(
    client: TestClient,
) -> None:
    assert client.get("/api/places").json() == []
    assert client.get("/api/junctions").json() == []
    assert client.get("/api/map").json() == {"nodes": [], "edges": [], "routes": [],
                                             "scanning": False,
                                             "rejected_junctions": []}  # fmt: skip
    here = client.post("/api/places", json={"name": "desk", "here": True})
    assert here.status_code == 409
    assert "no route has references" in here.json()["detail"] and here.json()["hint"]


@pytest.mark.parametrize(
    "body",
    [
        {"name": "x"},  # neither a route point nor here
        {"name": "x", "here": True, "route_id": 1, "distance_m": 2.0},  # both
        {"name": "x", "route_id": 1},  # no distance
        {"name": "x", "here": True, "route_id": 1},  # here, and half a point
        {"name": "  ", "route_id": 1, "distance_m": 2.0},
        {"name": "x", "route_id": 1, "distance_m": -1.0},
        {"name": "x", "route_id": 1, "distance_m": 2.0, "colour": "red"},
    ],
)
def test_malformed_places_are_422(client: TestClient, body: dict[str, Any]) -> None:
    assert client.post("/api/places", json=body).status_code == 422


def test_unknown_ids_are_404(client: TestClient) -> None:
    assert client.post("/api/places", json={"name": "x", "route_id": 99, "distance_m": 1.0}
                       ).status_code == 404  # fmt: skip
    assert client.delete("/api/places/5").status_code == 404
    assert client.delete("/api/junctions/5").status_code == 404
    assert client.post("/api/plans", json={"goal_place_id": 5}).status_code == 404
    plan = client.post("/api/plans", json={"goal": {"route_id": 9, "distance_m": 1.0}})
    assert plan.status_code == 404 and "no complete route 9" in plan.json()["detail"]
    assert client.post("/api/plans", json={}).status_code == 422


def test_a_taught_route_is_on_the_map_with_its_places_and_a_plan_along_it(
    client: TestClient,
) -> None:
    rt = _runtime(client)
    rt.sim_reset(0.0, 0.0, 0.0, "12:37-sunny")
    rt.hardware.clock.sleep(1.0)
    route_id = client.post("/api/teach/start", json={"name": "lane"}).json()["route_id"]
    drive_polyline(rt, [(0.0, 0.0), (12.0, 0.0)])
    length = client.post("/api/teach/stop").json()["length_m"]
    assert client.post(f"/api/routes/{route_id}/references", json={}).status_code == 200

    too_far = client.post("/api/places", json={"name": "x", "route_id": route_id,
                                               "distance_m": length + 5})  # fmt: skip
    assert too_far.status_code == 422 and "length" in too_far.json()["detail"]
    made = client.post("/api/places", json={"name": "bench", "route_id": route_id,
                                            "distance_m": 5.0})  # fmt: skip
    assert made.status_code == 201
    place = made.json()
    assert place["name"] == "bench" and place["distance_m"] == 5.0 and place["place_id"] > 0

    # the robot stands near the route's end, facing along it: "here" finds it there
    here = client.post("/api/places", json={"name": "end", "here": True})
    assert here.status_code == 201, here.json()
    assert here.json()["route_id"] == route_id and here.json()["direction"] == "forward"
    assert here.json()["distance_m"] == pytest.approx(length, abs=1.0)

    assert _runtime(client).junctions.wait_scans(60.0)
    net = client.get("/api/map").json()
    kinds = {n["id"]: n["kind"] for n in net["nodes"]}
    assert kinds[f"place:{place['place_id']}"] == "place"
    assert f"route:{route_id}:start" in kinds and f"route:{route_id}:end" in kinds
    axis_m = net["routes"][0]["length_m"]  # the navigator's axis: wheel travel
    assert axis_m == pytest.approx(length, abs=0.1)
    assert sum(e["length_m"] for e in net["edges"]) == pytest.approx(axis_m)
    assert all({"from", "to", "route_id", "from_m", "to_m", "length_m"} <= set(e)
               for e in net["edges"])  # fmt: skip
    bench = next(n for n in net["nodes"] if n["place_id"] == place["place_id"])
    assert bench["x_m"] == pytest.approx(5.0, abs=0.3) and abs(bench["y_m"]) < 0.3
    assert len(net["routes"]) == 1 and len(net["routes"][0]["path"]) >= 2
    drawn = net["routes"][0]  # each point's distance along the route: the page's axis
    assert len(drawn["distances_m"]) == len(drawn["path"]) and drawn["distances_m"][0] == 0.0
    assert drawn["distances_m"][-1] == pytest.approx(axis_m)
    assert drawn["distances_m"] == sorted(drawn["distances_m"])
    before = rt.network.revision()  # the live view redraws the network when this changes
    assert rt.network.revision() == before
    layer = client.app.state.live_view.layers[0]  # type: ignore[attr-defined]
    deadline = time.monotonic() + 5.0
    while f"/network/labels/place_{place['place_id']}" not in layer.nodes:
        assert time.monotonic() < deadline, sorted(layer.nodes)
        time.sleep(0.05)
    assert f"/network/routes/{route_id}" in layer.nodes

    plan = client.post("/api/plans", json={
        "goal_place_id": place["place_id"],
        "start": {"route_id": route_id, "distance_m": 10.0, "facing": "forward"},
        "turn_penalty_m": 4.0,
    })  # fmt: skip
    assert plan.status_code == 200, plan.json()
    body = plan.json()
    assert body["state"] == "planned" and body["executed"] is False
    assert "POST /api/missions" in body["notice"]
    assert body["plan"] == [{"route_id": route_id, "from_m": 10.0, "to_m": 5.0,
                             "direction": "reverse", "turn_deg": 180.0, "length_m": 5.0}]
    assert body["cost_m"] == pytest.approx(9.0) and body["turnarounds"] == 1

    # from where the robot is (near the end, facing along): back along the route
    located = client.post("/api/plans", json={"goal_place_id": place["place_id"]})
    assert located.status_code == 200 and located.json()["plan"][0]["direction"] == "reverse"

    assert client.delete(f"/api/places/{here.json()['place_id']}").status_code == 204
    assert rt.network.revision() != before

    # the operator joins a second route at the lane's end: taught from there, facing on
    # along the lane (relative heading 0) before it turns left
    side = client.post("/api/teach/start", json={"name": "side"}).json()["route_id"]
    drive_polyline(rt, [(12.0, 0.0), (12.0, 4.0)])
    side_m = client.post("/api/teach/stop").json()["length_m"]
    joint = {"route_a": route_id, "distance_a_m": axis_m, "route_b": side,
             "distance_b_m": 0.0, "relative_heading_deg": 0.0}  # fmt: skip
    for bad, code in (
        ({**joint, "route_b": route_id}, 422),  # one route
        ({**joint, "distance_b_m": side_m + 3.0}, 422),  # beyond its end
        ({**joint, "route_b": 99}, 404),
        ({**joint, "relative_heading_deg": 1e9}, 422),
        ({**joint, "source": "scan"}, 422),  # unknown field
    ):
        answer = client.post("/api/junctions", json=bad)
        assert answer.status_code == code, (bad, answer.json())
    made_j = client.post("/api/junctions", json=joint)
    assert made_j.status_code == 201, made_j.json()
    junction = made_j.json()
    assert junction["source"] == "operator" and junction["confidence"] == 1.0
    assert junction["id"] in [j["id"] for j in client.get("/api/junctions").json()]
    again = client.post("/api/junctions", json=joint)
    assert again.status_code == 409 and "joined there already" in again.json()["detail"]
    assert _runtime(client).junctions.wait_scans(60.0)  # the side route's own scan keeps it
    assert junction["id"] in [j["id"] for j in client.get("/api/junctions").json()]
    joined = client.get("/api/map").json()
    assert {r["group"] for r in joined["routes"]} == {min(route_id, side)}  # one group now
    side_end = next(n for n in joined["nodes"] if n["id"] == f"route:{side}:end")
    assert (side_end["x_m"], side_end["y_m"]) == pytest.approx((axis_m, side_m), abs=0.5)

    gone = client.delete(f"/api/routes/{route_id}")
    assert gone.status_code == 200
    assert gone.json()["places"] == [{"id": place["place_id"], "name": "bench"}]
    assert junction["id"] in gone.json()["junctions"]
    assert client.get("/api/places").json() == []
