"""E-STOP latch and teleop dead-man over the real transport: uvicorn on a loopback port,
WebSocket clients over TCP, measured against the simulated robot's ground truth.

Times are wall-clock from the client's last command: "commanded" is when the console sent
the brake to the robot (`RobotGate.last_brake_s`), "at rest" when the simulated robot's true
speed reached zero. Target (DESIGN section 5): commanded <= 0.5 s, at rest <= 1.0 s from
0.5 m/s.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from websockets.sync.client import ClientConnection, connect

from tests.live_server import LiveConsole, sim_console

#: Latencies and rates on the wall clock: `make test` runs these alone.
pytestmark = pytest.mark.serial

DRIVE_MPS = 0.5
COMMANDED_MAX_S = 0.5
AT_REST_MAX_S = 1.0


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveConsole]:
    with sim_console(tmp_path_factory.mktemp("live") / "routes_db") as console:
        yield console


@pytest.fixture
def api(live: LiveConsole) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=live.url, timeout=10.0) as client:
        yield client
        client.post("/api/estop/release")


def _teleop(live: LiveConsole, name: str) -> tuple[ClientConnection, dict[str, Any]]:
    ws = connect(f"ws://127.0.0.1:{live.port}/ws/teleop?name={name}", open_timeout=10)
    hello = json.loads(ws.recv(timeout=5))
    assert hello["type"] == "hello"
    return ws, hello


def _true_speed(live: LiveConsole) -> float:
    state = live.runtime.hardware.sim.model.state
    return abs(state.v_mps) + abs(state.omega_radps)


def _drive_to_speed(ws: ClientConnection, live: LiveConsole, v: float = DRIVE_MPS) -> float:
    """Send `v` at 20 Hz until the true speed is within 2 % of it; the time of the last send."""
    deadline = time.monotonic() + 10.0
    seq = 0
    while time.monotonic() < deadline:
        seq += 1
        ws.send(json.dumps({"v": v, "w": 0.0, "seq": seq}))
        last = time.monotonic()
        reply = json.loads(ws.recv(timeout=5))
        assert reply["type"] == "ack", reply
        if abs(live.runtime.hardware.sim.model.state.v_mps - v) < 0.02 * v:
            return last
        time.sleep(0.05)
    raise AssertionError("the robot never reached the teleop speed")


def _time_to_rest(live: LiveConsole, since: float, timeout_s: float = 3.0) -> float:
    deadline = since + timeout_s
    while time.monotonic() < deadline:
        if _true_speed(live) < 1e-3:
            return time.monotonic() - since
        time.sleep(0.002)
    raise AssertionError("the robot did not come to rest")


def _brake_delay(live: LiveConsole, since: float, timeout_s: float = 2.0) -> float:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        braked = live.runtime.gate.last_brake_s
        if braked is not None and braked > since:
            return braked - since
        time.sleep(0.002)
    raise AssertionError("no brake was commanded")


def _settle(live: LiveConsole) -> None:
    assert _wait(lambda: _true_speed(live) < 1e-3 and live.runtime.teleop.holder is None, 4.0)


def _wait(predicate: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


# ------------------------------------------------------------------------------- dead-man


def _silence(ws: ClientConnection) -> None:
    """The page froze with its socket open."""


def _abort(ws: ClientConnection) -> None:
    """The client vanished: the TCP connection drops without a close frame."""
    ws.socket.close()


def _close(ws: ClientConnection) -> None:
    """The tab closed: a clean WebSocket close."""
    ws.close()


def _release(ws: ClientConnection) -> None:
    """The operator let go: the page sends one explicit stop."""
    ws.send(json.dumps({"v": 0.0, "w": 0.0, "deadman": False, "seq": 10**6}))


@pytest.mark.parametrize("case", [_silence, _abort, _close, _release], ids=lambda f: f.__name__)
def test_the_deadman_brakes_within_half_a_second_and_the_robot_rests_within_one(
    live: LiveConsole, api: httpx.Client, case: Any
) -> None:
    _settle(live)
    ws, _ = _teleop(live, "deadman")
    try:
        last = _drive_to_speed(ws, live)
        case(ws)
        commanded = _brake_delay(live, last)
        at_rest = _time_to_rest(live, last)
    finally:
        ws.close()
    print(f"dead-man {case.__name__}: commanded {commanded:.3f} s, at rest {at_rest:.3f} s")
    assert commanded <= COMMANDED_MAX_S
    assert at_rest <= AT_REST_MAX_S
    reason = api.get("/api/status").json()["last_stop_reason"]
    if case in (_silence, _abort, _close):
        assert reason is not None and "teleop" in reason


# ------------------------------------------------------------------------------- E-STOP


def _keep_sending(live: LiveConsole, name: str, stop: threading.Event, out: list[Any]) -> None:
    """A client that ignores everything and keeps sending 0.4 m/s at 20 Hz."""
    ws, _ = _teleop(live, name)
    seq = 0
    try:
        while not stop.is_set():
            seq += 1
            ws.send(json.dumps({"v": 0.4, "w": 0.0, "seq": seq}))
            with_reply = json.loads(ws.recv(timeout=5))
            out.append(with_reply)
            time.sleep(0.05)
    finally:
        ws.close()


@pytest.mark.parametrize(
    "body",
    [None, b'{"reason": 5}', json.dumps({"reason": "x" * 200}).encode(), b"{broken", b"[]"],
    ids=["none", "number", "long", "broken", "array"],
)
def test_estop_with_any_body_latches_against_clients_that_keep_sending(
    live: LiveConsole, api: httpx.Client, body: bytes | None
) -> None:
    _settle(live)
    ws, _ = _teleop(live, "driver")
    stop = threading.Event()
    replies: list[Any] = []
    other_replies: list[Any] = []
    threads: list[threading.Thread] = []
    try:
        _drive_to_speed(ws, live, 0.4)
        ws.close()  # hand over to the two stubborn clients below, one after the other
        threads.append(
            threading.Thread(target=_keep_sending, args=(live, "stubborn", stop, replies))
        )
        threads[-1].start()
        assert _wait(lambda: any(r["type"] == "ack" for r in replies), 5.0)
        pressed = time.monotonic()
        headers = {"Content-Type": "application/json"}
        response = api.post("/api/estop", content=body, headers=headers)
        assert response.status_code == 200, response.text
        at_rest = _time_to_rest(live, pressed)
        threads.append(
            threading.Thread(target=_keep_sending, args=(live, "tab2", stop, other_replies))
        )
        threads[-1].start()
        start = live.runtime.sim_truth()
        time.sleep(1.0)  # 20 commands from each client
        end = live.runtime.sim_truth()
    finally:
        stop.set()
        for thread in threads:
            thread.join(timeout=5.0)
    print(f"E-STOP ({body!r:.20}): at rest {at_rest:.3f} s after the press")
    assert at_rest <= AT_REST_MAX_S
    assert abs(end.x_m - start.x_m) + abs(end.y_m - start.y_m) < 1e-3
    assert _true_speed(live) < 1e-3
    after = [r for r in replies if r.get("type") in ("ack", "error")][-10:]
    assert after and all(r["type"] == "error" and r["code"] == "estop" for r in after), after
    assert other_replies and all(r.get("code") == "estop" for r in other_replies), other_replies
    status = api.get("/api/status").json()
    assert status["estop"] is True and status["teleop_holder"] is None
    reason = status["estop_reason"]
    assert reason.startswith("e-stop") and len(reason) <= len("e-stop: ") + 80
    # released: the same kind of client drives again
    assert api.post("/api/estop/release").json() == {"detail": "released"}
    assert api.get("/api/status").json()["estop"] is False
    ws, _ = _teleop(live, "after")
    try:
        _drive_to_speed(ws, live, 0.2)
    finally:
        ws.close()


def test_a_silent_holder_loses_teleop_after_two_seconds_and_takeover_is_immediate(
    live: LiveConsole, api: httpx.Client
) -> None:
    _settle(live)
    alice, _ = _teleop(live, "alice")
    bob, hello = _teleop(live, "bob")
    try:
        alice.send(json.dumps({"v": 0.1, "w": 0.0, "seq": 1}))
        assert json.loads(alice.recv(timeout=5))["type"] == "ack"
        bob.send(json.dumps({"v": 0.1, "w": 0.0, "seq": 1}))
        busy = json.loads(bob.recv(timeout=5))
        assert busy["type"] == "busy" and busy["holder"].startswith("alice@")
        # alice goes silent: after 2 s bob's command takes the role and alice is told
        time.sleep(live.runtime.params.holder_idle_s + 0.2)
        bob.send(json.dumps({"v": 0.1, "w": 0.0, "seq": 2}))
        assert json.loads(bob.recv(timeout=5))["type"] == "ack"
        assert json.loads(alice.recv(timeout=5))["type"] == "revoked"
        # alice takes it back explicitly, at once; bob is told who took it
        alice.send(json.dumps({"takeover": True}))
        assert json.loads(alice.recv(timeout=5)) == {"type": "holder", "holder": _id(api)}
        revoked = json.loads(bob.recv(timeout=5))
        assert revoked["type"] == "revoked" and revoked["holder"].startswith("alice@")
        bob.send(json.dumps({"v": 0.1, "w": 0.0, "seq": 3}))
        assert json.loads(bob.recv(timeout=5))["type"] == "busy"
        assert hello["limits"]["deadman_s"] == live.runtime.params.deadman_s
    finally:
        alice.close()
        bob.close()


def _id(api: httpx.Client) -> str:
    holder = api.get("/api/status").json()["teleop_holder"]
    assert holder is not None
    return str(holder)
