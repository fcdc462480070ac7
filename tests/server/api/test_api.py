"""REST and WebSocket API against the real Runtime on the simulator (TestClient, no mocks)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server.app import create_app
from server.config import ServerSettings, Settings
from tests.conftest import TEST_CLIENT_HOST


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    os.environ.pop("RETRACE_CONFIG", None)
    data: Path = tmp_path_factory.mktemp("api") / "routes_db"
    app = create_app(
        Settings(
            hardware="sim",
            routes_db=data,
            server=ServerSettings(allowed_hosts=[TEST_CLIENT_HOST]),
        )
    )
    with TestClient(app) as test_client:
        yield test_client


def _runtime(client: TestClient) -> Any:
    return client.app.state.runtime  # type: ignore[attr-defined]


def _wait(predicate: Any, timeout_s: float = 5.0, step_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return False


def _speed(client: TestClient) -> float:
    robot = client.get("/api/status").json()["robot"]
    return abs(robot.get("v_mps", 0.0)) + abs(robot.get("omega_radps", 0.0))


DESIGN_ENDPOINTS = {
    ("/api/status", "get"),
    ("/api/estop", "post"),
    ("/api/teach/start", "post"),
    ("/api/teach/stop", "post"),
    ("/api/routes", "get"),
    ("/api/routes/{route_id}", "get"),
    ("/api/routes/{route_id}", "delete"),
    ("/api/routes/{route_id}/references", "post"),
    ("/api/runs", "post"),
    ("/api/runs/{run_id}", "get"),
    ("/api/runs/{run_id}/stop", "post"),
    ("/api/sim/reset", "post"),
    ("/api/sim/truth", "get"),
    ("/api/places", "post"),
    ("/api/places", "get"),
    ("/api/places/{place_id}", "delete"),
    ("/api/map", "get"),
    ("/api/junctions", "get"),
    ("/api/junctions/{junction_id}", "delete"),
}


def test_openapi_document_lists_every_design_endpoint(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    present = {(path, method) for path, ops in doc["paths"].items() for method in ops}
    assert present >= DESIGN_ENDPOINTS, DESIGN_ENDPOINTS - present
    schemas = doc["components"]["schemas"]
    assert {"StatusPublic", "RunPublic", "ReferenceRequest", "TeachStart"} <= set(schemas)
    assert client.get("/docs").status_code == 200


def test_status_reports_the_simulator_idle(client: TestClient) -> None:
    # the robot's state is {} until the control loop has read the first SIP after start-up
    deadline = time.monotonic() + 10.0
    body = client.get("/api/status").json()
    while not body["robot"] and time.monotonic() < deadline:
        time.sleep(0.05)
        body = client.get("/api/status").json()
    assert body["hardware"] == "sim"
    assert body["mode"] == "idle"
    assert body["viser_path"] == "/viser/"
    assert body["token_required"] is False
    assert {"x_m", "y_m", "theta_deg", "battery_v"} <= set(body["robot"])
    assert "last_stop_reason" in body


def test_sim_reset_places_the_robot_and_truth_reports_it(client: TestClient) -> None:
    assert (
        client.post("/api/sim/reset", json={"x_m": 1.5, "y_m": -0.5, "theta_deg": 30.0}).status_code
        == 200
    )
    truth = client.get("/api/sim/truth").json()
    assert truth["x_m"] == pytest.approx(1.5, abs=0.01)
    assert truth["y_m"] == pytest.approx(-0.5, abs=0.01)
    assert truth["theta_deg"] == pytest.approx(30.0, abs=0.5)
    bad = client.post("/api/sim/reset", json={"x_m": "nan"})
    assert bad.status_code == 422
    client.post("/api/sim/reset", json={"x_m": 0.0, "y_m": 0.0, "theta_deg": 0.0})


def test_unknown_ids_are_404_and_bad_parameters_422(client: TestClient) -> None:
    assert client.get("/api/routes/999999").status_code == 404
    assert client.delete("/api/routes/999999").status_code == 404
    assert client.get("/api/runs/999999").status_code == 404
    assert client.post("/api/runs", json={"route_id": 999999}).status_code == 404
    assert client.post("/api/runs", json={"route_id": 1, "method": "astar"}).status_code == 422
    too_small = client.post("/api/routes/1/references", json={"max_separation_m": -1.0})
    assert too_small.status_code == 422
    assert client.post("/api/teach/start", json={"name": "   "}).status_code == 422
    assert client.post("/api/teach/stop").status_code == 409  # not teaching


def test_bad_input_gets_a_clear_4xx_never_a_500(client: TestClient) -> None:
    huge = "99999999999999999999"
    for method, path in (
        ("get", f"/api/routes/{huge}"),
        ("delete", f"/api/routes/{huge}"),
        ("get", f"/api/runs/{huge}"),
        ("get", "/api/runs?route_id=-2478000000000000000000"),
        ("get", "/api/routes/0"),
    ):
        assert getattr(client, method)(path).status_code == 422, path
    assert client.post("/api/runs", json={"route_id": 2**63}).status_code == 422
    for bad in ("NaN", "Infinity", "-Infinity"):
        response = client.put(
            "/api/speed_limit",
            content=f'{{"max_speed_mps": {bad}}}',
            headers={"Content-Type": "application/json"},
        )
        assert response.status_code == 422, bad
    far = client.post("/api/sim/reset", json={"x_m": 1e308, "y_m": 0.0, "theta_deg": 0.0})
    assert far.status_code == 422 and "outside the world" in far.json()["detail"]
    misspelt = client.post("/api/runs", json={"route_id": 1, "methd": "matsumoto"})
    assert misspelt.status_code == 422 and "methd" in misspelt.text
    missing = client.get("/api/routes/999999")
    assert missing.status_code == 404 and missing.json()["detail"] == "no route 999999"


@pytest.mark.slow
def test_a_route_shorter_than_a_metre_is_not_saved_and_cannot_be_run(client: TestClient) -> None:
    started = client.post("/api/teach/start", json={"name": "stub"}).json()
    assert _wait(lambda: client.get("/api/teach").json()["frames"] >= 1, 5.0)
    stopped = client.post("/api/teach/stop")
    assert stopped.status_code == 422
    detail = stopped.json()["detail"]
    assert "not saved" in detail and f"incomplete route {started['route_id']}" in detail
    assert client.get("/api/status").json()["mode"] == "idle"
    route = client.get(f"/api/routes/{started['route_id']}").json()
    assert route["complete"] is False and route["frames"] >= 1  # the frames are kept
    refused = client.post("/api/runs", json={"route_id": started["route_id"]})
    assert refused.status_code == 409 and "incomplete" in refused.json()["detail"]
    gone = client.delete(f"/api/routes/{started['route_id']}")
    assert gone.status_code == 200 and gone.json()["places"] == []


def test_teleop_drives_clamps_and_a_second_operator_sees_who_holds_it(
    client: TestClient,
) -> None:
    runtime = _runtime(client)
    v_max = runtime.params.max_teleop_mps
    before = runtime.sim_truth()
    with client.websocket_connect("/ws/teleop?name=alice") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["client_id"].startswith("alice@")
        ws.send_json({"v": 50.0, "w": 0.0, "seq": 1})
        ack = ws.receive_json()
        assert ack == {"type": "ack", "seq": 1, "v": v_max, "w": 0.0}
        # a second operator is told who holds teleop, and its commands are refused as busy
        with client.websocket_connect("/ws/teleop?name=bob") as other:
            greeting = other.receive_json()
            assert greeting["type"] == "hello" and greeting["holder"] == hello["client_id"]
            other.send_json({"v": 0.3, "w": 0.0, "seq": 1})
            busy = other.receive_json()
            assert busy["type"] == "busy" and busy["holder"] == hello["client_id"]
        for seq in range(2, 22):
            ws.send_json({"v": 0.3, "w": 0.0, "seq": seq})
            assert ws.receive_json()["v"] == pytest.approx(0.3)
            time.sleep(0.05)
        assert client.get("/api/status").json()["teleop_holder"] == hello["client_id"]
        # an out-of-order (old) seq is ignored: no ack
        ws.send_json({"v": 0.3, "w": 0.0, "seq": 3})
        ws.send_json({"v": 0.0, "w": 0.0, "seq": 30, "deadman": False})
        assert ws.receive_json()["seq"] == 30
    after = runtime.sim_truth()
    assert math.hypot(after.x_m - before.x_m, after.y_m - before.y_m) > 0.05
    assert _wait(lambda: _speed(client) < 1e-3, timeout_s=3.0)
    assert _wait(lambda: client.get("/api/status").json()["teleop_holder"] is None, 2.0)


@pytest.mark.serial
def test_teleop_silence_stops_the_robot_without_closing(client: TestClient) -> None:
    with client.websocket_connect("/ws/teleop") as ws:
        assert ws.receive_json()["type"] == "hello"
        for seq in range(1, 11):
            ws.send_json({"v": 0.2, "w": 0.0, "seq": seq})
            ws.receive_json()
            time.sleep(0.05)
        assert _wait(lambda: _speed(client) > 0.05, timeout_s=2.0)
        silent = time.monotonic()
        assert _wait(lambda: _speed(client) < 1e-3, timeout_s=3.0)
        # 0.4 s dead-man + braking from 0.2 m/s (0.07 s at 3 m/s^2) + one status period
        assert time.monotonic() - silent < 1.0


def test_teleop_rejects_malformed_and_oversized_messages(client: TestClient) -> None:
    with client.websocket_connect("/ws/teleop") as ws:
        assert ws.receive_json()["type"] == "hello"
        ws.send_text('{"v": "fast"}')
        assert ws.receive_json()["type"] == "error"
        ws.send_text("not json")
        assert ws.receive_json()["type"] == "error"
        ws.send_text('{"v": 0.1, "w": 0.0, "pad": "' + "x" * 1000 + '"}')
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
        assert closed.value.code == 1009


def test_estop_always_works_and_is_reported(client: TestClient) -> None:
    with client.websocket_connect("/ws/teleop") as ws:
        me = ws.receive_json()["client_id"]
        replies = []
        for seq in range(1, 20):
            ws.send_json({"v": 0.3, "w": 0.0, "seq": seq})
            replies.append(ws.receive_json()["type"])
            time.sleep(0.05)
        # a socket closed by the previous test may hold teleop for a moment: then busy
        assert replies[-5:] == ["ack"] * 5, replies
        assert client.get("/api/status").json()["teleop_holder"] == me
        assert client.post("/api/estop", json={"reason": "test"}).status_code == 200
        assert ws.receive_json() == {"type": "revoked", "reason": "e-stop: test"}
        assert ws.receive_json() == {"type": "estop", "detail": "e-stop: test"}
        assert _wait(lambda: _speed(client) < 1e-3, timeout_s=2.0)
        # latched: the same socket cannot drive again
        ws.send_json({"v": 0.3, "w": 0.0, "seq": 100})
        refused = ws.receive_json()
        assert refused["type"] == "error" and refused["code"] == "estop"
    status = client.get("/api/status").json()
    assert status["last_stop_reason"] is not None and "e-stop" in status["last_stop_reason"]
    assert status["estop"] is True and status["estop_reason"] == "e-stop: test"
    assert client.post("/api/estop").status_code == 200  # also without a body, when idle
    huge = client.post("/api/estop", content=b"x" * 200_000)  # over the 64 KiB body limit
    assert huge.status_code == 200
    assert client.post("/api/estop/release").status_code == 200
    assert client.get("/api/status").json()["estop"] is False


def test_telemetry_pushes_status_and_pose(client: TestClient) -> None:
    with client.websocket_connect("/ws/telemetry") as ws:
        seen: set[str] = set()
        deadline = time.monotonic() + 5.0
        while not {"status", "pose"} <= seen and time.monotonic() < deadline:
            message = ws.receive_json()
            assert message["type"] == "telemetry"
            seen |= set(message) - {"type"}
        assert {"status", "pose"} <= seen


def test_speed_limit_round_trips(client: TestClient) -> None:
    response = client.put("/api/speed_limit", json={"max_speed_mps": 0.3})
    assert response.status_code == 200
    assert response.json()["max_speed_mps"] == pytest.approx(0.3)
    assert client.get("/api/status").json()["speed_limit_mps"] == pytest.approx(0.3)
    assert client.put("/api/speed_limit", json={"max_speed_mps": 0}).status_code == 422


def test_the_viser_page_and_socket_are_served_on_the_console_port(client: TestClient) -> None:
    page = client.get("/viser/", headers={"Accept-Encoding": "gzip"})
    assert page.status_code == 200
    assert page.headers["content-encoding"] == "gzip"
    assert b"<html" in page.content[:2000].lower() or b"<!doctype" in page.content[:200].lower()
    import viser

    protocol = f"viser-v{viser.__version__}"
    with client.websocket_connect("/viser", subprotocols=[protocol]) as ws:
        assert ws.accepted_subprotocol == protocol
        first = ws.receive_bytes()  # viser's msgpack state replay
        assert len(first) > 0
    foreign = {"Origin": "http://evil.example"}
    with pytest.raises(WebSocketDisconnect), client.websocket_connect("/viser", headers=foreign):
        pass


def test_binding_a_network_address_requires_the_token(client: TestClient, tmp_path: Path) -> None:
    settings = Settings(
        hardware="sim",
        routes_db=tmp_path / "db",
        server=ServerSettings(
            host="0.0.0.0", token="field-token-42", allowed_hosts=[TEST_CLIENT_HOST]
        ),
    )
    app = create_app(settings, runtime=_runtime(client), live_view=False)
    with TestClient(app) as anonymous:
        assert anonymous.get("/api/status").status_code == 401
        assert anonymous.post("/api/estop").status_code == 401
        assert anonymous.get("/").status_code == 401
        assert anonymous.get("/viser/").status_code == 401
        for path in ("/ws/teleop", "/ws/telemetry", "/viser"):
            with pytest.raises(WebSocketDisconnect), anonymous.websocket_connect(path):
                pass
        authorised = {"Authorization": "Bearer field-token-42"}
        status = anonymous.get("/api/status", headers=authorised)
        assert status.status_code == 200 and status.json()["token_required"] is True
        with anonymous.websocket_connect("/ws/teleop?token=field-token-42") as ws:
            assert ws.receive_json()["type"] == "hello"


def test_a_generated_token_is_printed_when_none_is_configured(
    client: TestClient, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    settings = Settings(
        hardware="sim",
        routes_db=tmp_path / "db",
        server=ServerSettings(host="0.0.0.0", allowed_hosts=[TEST_CLIENT_HOST]),
    )
    app = create_app(settings, runtime=_runtime(client), live_view=False)
    with TestClient(app) as anonymous:
        token = app.state.access_token
        assert token and len(token) >= 24
        assert anonymous.get("/api/status").status_code == 401
        assert anonymous.get("/api/status", headers={"X-Retrace-Token": token}).status_code == 200
    assert token in capsys.readouterr().err


@pytest.mark.slow
def test_route_lifecycle_teach_rename_thumbnail_references_run_stop_delete(
    client: TestClient,
) -> None:
    from server.eval.scripted import drive_polyline

    runtime = _runtime(client)
    client.post("/api/sim/reset", json={"x_m": 0.0, "y_m": 0.0, "theta_deg": 0.0})
    started = client.post("/api/teach/start", json={"name": "api route"})
    assert started.status_code == 200
    route_id = started.json()["route_id"]
    assert client.post("/api/teach/start", json={"name": "again"}).status_code == 409
    assert client.get("/api/status").json()["mode"] == "teaching"
    drive_polyline(runtime, [[0.0, 0.0], [2.0, 0.0]])
    progress = client.get("/api/teach").json()
    assert progress["active"] and progress["route_id"] == route_id and progress["frames"] > 5
    summary = client.post("/api/teach/stop").json()
    assert summary["route_id"] == route_id and summary["length_m"] > 1.5

    # the robot stands where teaching ended: a run is refused with what to do, nothing moves
    refused = client.post("/api/runs", json={"route_id": route_id})
    assert refused.status_code == 409
    assert "still where teaching ended" in refused.json()["detail"]
    assert "Put robot at route start" in refused.json()["hint"]
    assert client.get(f"/api/routes/{route_id}").json()["reference_count"] is None
    back = client.post("/api/sim/to_route_start", json={"route_id": route_id})
    assert back.status_code == 200 and abs(back.json()["x_m"]) < 0.05
    assert client.post("/api/sim/to_route_start", json={"route_id": 10**6}).status_code == 404
    assert runtime.store.route(route_id).info["sim_realism"] == "campus"  # the default preset
    started = client.post("/api/runs", json={"route_id": route_id}).json()
    assert started["references_selected"] is True and "defaults" in started["notice"]
    assert "preset" not in started["notice"]  # repeated under the preset it was taught in
    assert client.post(f"/api/runs/{started['run_id']}/stop").json()["state"] == "stopped"

    listed = {r["id"]: r for r in client.get("/api/routes").json()}
    assert listed[route_id]["name"] == "api route" and listed[route_id]["complete"]
    thumb = client.get(listed[route_id]["thumbnail_url"])
    assert thumb.status_code == 200 and thumb.content[:8] == b"\x89PNG\r\n\x1a\n"
    renamed = client.patch(f"/api/routes/{route_id}", json={"name": "renamed"})
    assert renamed.status_code == 200 and renamed.json()["name"] == "renamed"

    refs = client.post(
        f"/api/routes/{route_id}/references", json={"max_separation_m": 0.5, "max_rotation_deg": 5}
    ).json()
    assert refs["count"] >= 3 and refs["bytes"] > 0 and refs["mode"] == "fixed"
    adaptive = client.post(f"/api/routes/{route_id}/references", json={"mode": "adaptive"})
    assert adaptive.status_code == 200 and adaptive.json()["mode"] == "adaptive"
    assert adaptive.json()["count"] >= 2 and adaptive.json()["params"]["adaptive"]
    bad = client.post(f"/api/routes/{route_id}/references", json={"mode": "sparse"})
    assert bad.status_code == 422
    refs = client.post(
        f"/api/routes/{route_id}/references", json={"max_separation_m": 0.5, "max_rotation_deg": 5}
    ).json()  # the run below uses the newest set: the fixed one again
    assert client.get(f"/api/routes/{route_id}").json()["reference_count"] == refs["count"]

    client.post("/api/sim/to_route_start", json={"route_id": route_id})
    found = client.post(f"/api/routes/{route_id}/localise").json()
    assert found["on_route"] and found["can_start"] and not found["beside_path"], found
    assert found["distance_m"] == 0.0 or found["distance_m"] < 0.5
    assert abs(found["parallax_deg"]) < 1.0  # at the start, on the path
    started = client.post("/api/runs", json={"route_id": route_id, "method": "zk"}).json()
    assert started["references_selected"] is False and started["notice"] is None
    run_id = started["run_id"]
    assert client.get(f"/api/runs/{run_id}").json()["state"] == "running"
    assert client.delete(f"/api/routes/{route_id}").status_code == 409  # in use
    with client.websocket_connect("/ws/teleop") as ws:  # no teleop during a run
        ws.receive_json()
        ws.send_json({"v": 0.2, "w": 0.0})
        refused = ws.receive_json()
        assert refused["type"] == "error" and "run" in refused["detail"]
    time.sleep(0.5)
    stopped = client.post(f"/api/runs/{run_id}/stop").json()
    assert stopped["state"] == "stopped" and stopped["stop_code"] == "stopped by operator"
    assert any(r["id"] == run_id for r in client.get("/api/runs").json())
    assert _wait(lambda: _speed(client) < 1e-3, timeout_s=3.0)

    deleted = client.delete(f"/api/routes/{route_id}")
    assert deleted.status_code == 200 and deleted.json()["route_id"] == route_id
    assert client.get(f"/api/routes/{route_id}").status_code == 404
