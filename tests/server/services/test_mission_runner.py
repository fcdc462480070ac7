"""`MissionRunner` on the simulator through the real stack: two routes of the plaza's
network that meet head to head at (15, 0), driven as one mission (the first forward, the
second in reverse) to the second's start; hand-over refusals and a stop."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.assembly import build_runtime
from server.config import ServerSettings, Settings
from server.eval.scripted import teach_route
from server.hardware import hardware_from_sim
from server.services.mission_runner import MissionRunner
from server.services.runtime import Runtime
from server.sim.conditions import TEACHING_CONDITION
from server.sim.hardware import SimHardware
from tests.conftest import TEST_CLIENT_HOST

pytestmark = pytest.mark.slow


@dataclass(frozen=True)
class Leg:
    route_id: int
    from_m: float
    to_m: float
    direction: str


@dataclass
class Network:
    runtime: Runtime
    sim: SimHardware
    west: int
    west_m: float
    back: int
    back_m: float


#: Corner-back is taught from this far before its corner (m; the world's route: 20), so the
#: mission's reverse leg still turns round the corner and ends 8 m after it, on 12 m less of
#: teaching and of driving.
BACK_LEAD_M = 8.0


def _taught_points(sim: SimHardware, name: str) -> list[tuple[float, float]]:
    """The waypoints of the world's route `name` as taught here (corner-back's first leg
    cut to `BACK_LEAD_M`)."""
    points = [(float(x), float(y)) for x, y in sim.world.routes[name].waypoints]
    if name == "corner-back":
        (x0, y0), (x1, y1) = points[0], points[1]
        length = math.hypot(x1 - x0, y1 - y0)
        k = BACK_LEAD_M / length
        points[0] = (x1 + (x0 - x1) * k, y1 + (y0 - y1) * k)
    return points


@pytest.fixture(scope="module")
def network(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Network]:
    db = tmp_path_factory.mktemp("missions") / "routes_db"
    sim = SimHardware(world_name="plaza", condition=TEACHING_CONDITION, time_scale=50.0)
    settings = Settings(hardware="sim", routes_db=Path(db))
    runtime = build_runtime(settings, hardware=hardware_from_sim(sim))
    runtime.start()
    try:
        taught = {}
        for name in ("west", "corner-back"):
            points = _taught_points(sim, name)
            (x0, y0), (x1, y1) = points[0], points[1]
            heading = math.degrees(math.atan2(y1 - y0, x1 - x0))
            runtime.sim_reset(x0, y0, heading, TEACHING_CONDITION)
            summary, _ = teach_route(runtime, name, points)
            time.sleep(0.6)  # the scripted operator's hold on teleop lapses
            runtime.select_references(summary.route_id, 0.35, 5.0)
            taught[name] = (summary.route_id, runtime.get_route(summary.route_id).length_m)
        yield Network(runtime, sim, *taught["west"], *taught["corner-back"])
    finally:
        runtime.close()


def _at_west_start(net: Network) -> None:
    p = net.sim.world.routes["west"].start_pose
    net.runtime.sim_reset(p.x_m, p.y_m, math.degrees(p.theta_rad), TEACHING_CONDITION)
    net.sim.clock.sleep(0.5)


def _client(net: Network) -> TestClient:
    settings = Settings(hardware="sim", server=ServerSettings(allowed_hosts=[TEST_CLIENT_HOST]))
    return TestClient(create_app(settings, runtime=net.runtime, live_view=False))


def _wait_mission(client: TestClient, mission_id: int, timeout_s: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        m = client.get(f"/api/missions/{mission_id}").json()
        if m["state"] != "running" or time.monotonic() > deadline:
            return m
        time.sleep(0.2)


def test_a_mission_to_a_place_drives_one_route_forward_and_the_next_in_reverse(
    network: Network,
) -> None:
    """Issue 16 (c) through the real stack: the junction found by the scan after teaching,
    a place at corner-back's start, `POST /api/missions` from west's start: west forward,
    corner-back in reverse (round its corner), ending at the place."""
    net = network
    assert net.runtime.junctions.wait_scans(120.0)
    pair = {net.west, net.back}
    joins = [j for j in net.runtime.junctions.in_force() if {j.route_a, j.route_b} == pair]
    assert joins, net.runtime.junctions.in_force()
    _at_west_start(net)
    with _client(net) as client:
        place = client.post(
            "/api/places", json={"name": "corner", "route_id": net.back, "distance_m": 0.0}
        )
        assert place.status_code == 201, place.text
        started = client.post("/api/missions", json={"goal_place_id": place.json()["place_id"]})
        assert started.status_code == 200, started.text
        body = started.json()
        assert body["state"] == "running"
        assert [(g["route_id"], g["direction"]) for g in body["plan"]] == [
            (net.west, "forward"), (net.back, "reverse")
        ]
        assert client.post("/api/missions", json={"goal_place_id": 1}).status_code == 409
        done = _wait_mission(client, body["mission_id"], 300.0)
        print(f"\nmission: {done}")
        assert done["state"] == "completed", done["stop_reason"]
        assert all(g["state"] == "completed" and g["run_id"] for g in done["plan"])
        runs = [client.get(f"/api/runs/{g['run_id']}").json() for g in done["plan"]]
        assert [r["direction"] for r in runs] == ["forward", "reverse"]
        assert done["metrics"]["goal_error_m"] <= 0.5
        assert done["progress"] == 1.0
        assert client.get("/api/missions").json()[0]["mission_id"] == body["mission_id"]


def test_the_estop_ends_a_mission(network: Network) -> None:
    net = network
    _at_west_start(net)
    with _client(net) as client:
        body = client.post(
            "/api/missions", json={"goal": {"route_id": net.back, "distance_m": 0.0}}
        ).json()
        deadline = time.monotonic() + 30.0
        url = f"/api/missions/{body['mission_id']}"
        while client.get(url).json()["plan"][0]["run_id"] is None:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        net.sim.clock.sleep(1.0)
        assert client.post("/api/estop").status_code == 200
        done = _wait_mission(client, body["mission_id"], 30.0)
        assert client.post("/api/estop/release").status_code == 200
    assert done["state"] == "stopped"
    assert "e-stop" in (done["stop_reason"] or "")
    assert done["plan"][1]["run_id"] is None  # no leg started after it
    assert net.runtime.get_run(done["plan"][0]["run_id"]).state == "stopped"


def test_a_leg_that_does_not_start_where_the_robot_is_stops_the_mission(
    network: Network,
) -> None:
    net = network
    _at_west_start(net)  # the leg below starts at the far end of corner-back
    runner = MissionRunner(
        net.runtime,  # type: ignore[arg-type]
        [Leg(net.back, net.back_m, 0.0, "reverse")],
    )
    runner.start()
    done = runner.join(60.0)
    assert done.state == "stopped"
    assert done.stop_reason is not None and "hand-over failed" in done.stop_reason
    assert done.run_ids == (None,) and not net.sim.model.moving


def test_stopping_a_mission_stops_its_run(network: Network) -> None:
    net = network
    _at_west_start(net)
    runner = MissionRunner(
        net.runtime,  # type: ignore[arg-type]
        [Leg(net.west, 0.0, net.west_m, "forward"), Leg(net.back, net.back_m, 0.0, "reverse")],
    )
    runner.start()
    deadline = time.monotonic() + 30.0
    while runner.progress.run_ids[0] is None and time.monotonic() < deadline:
        time.sleep(0.05)
    net.sim.clock.sleep(2.0)
    runner.stop()
    done = runner.join(30.0)
    assert done.state == "stopped" and done.stop_reason is not None
    assert done.run_ids[1] is None  # the second leg never started
    first = net.runtime.get_run(done.run_ids[0])  # type: ignore[arg-type]
    assert first.state == "stopped"
    assert net.runtime.status().mode == "idle"
