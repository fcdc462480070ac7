"""`retrace bench` entry: teleop message -> serial write latency on loopback.

The whole console runs in-process exactly as `retrace serve --sim` does (uvicorn on an
ephemeral 127.0.0.1 port, the real `Runtime`, the simulated robot behind the real P3-AT
driver over TCP). A relay between the driver and the simulated robot's ARCOS port timestamps
every byte the driver writes and decodes it with the driver's own protocol module; a
WebSocket client sends `{"v", "w", "seq"}` on `/ws/teleop` at 20 Hz, each with a distinct
speed, and the latency of a message is the time from just before `send()` to the arrival of
the first VEL command carrying that speed (mm/s) at the relay.

Baseline measured in the same run: `P3atRobot.set_velocity()` called directly -> the same
relay (the driver and loopback alone, without the WebSocket, API and runtime).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: Commands per measurement and their rate (the page sends 20 Hz).
N_MESSAGES = 100
RATE_HZ = 20.0


@dataclass(frozen=True, slots=True)
class LatencyResult:
    """Latency percentiles (ms) of one path, and how many samples matched."""

    name: str
    p50_ms: float
    p99_ms: float
    max_ms: float
    samples: int
    sent: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "p50_ms": self.p50_ms,
            "p99_ms": self.p99_ms,
            "max_ms": self.max_ms,
            "samples": self.samples,
            "sent": self.sent,
        }


class TimestampingRelay:
    """A TCP relay driver <-> robot that records when each VEL command arrives.

    `vel_times[mm_s]` lists `time.perf_counter()` arrivals of VEL commands with that argument.
    """

    def __init__(self, upstream_port: int) -> None:
        from server.drivers.p3at import protocol as proto

        self._proto = proto
        self.upstream_port = upstream_port
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.port = int(self.listener.getsockname()[1])
        self.vel_times: dict[int, list[float]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._sockets: list[socket.socket] = []
        self._thread = threading.Thread(target=self._accept, name="bench-relay", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"socket://127.0.0.1:{self.port}"

    def first_after(self, mm_s: int, t0: float) -> float | None:
        with self._lock:
            times = self.vel_times.get(mm_s, [])
            later = [t for t in times if t >= t0]
        return later[0] if later else None

    def close(self) -> None:
        self._stop.set()
        for sock in [self.listener, *self._sockets]:
            with contextlib.suppress(OSError):
                sock.close()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self.listener.accept()
            except OSError:
                return
            upstream = socket.create_connection(("127.0.0.1", self.upstream_port))
            for sock in (client, upstream):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sockets += [client, upstream]
            threading.Thread(target=self._pump, args=(client, upstream, True), daemon=True).start()
            threading.Thread(target=self._pump, args=(upstream, client, False), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, from_driver: bool) -> None:
        parser = self._proto.CommandParser() if from_driver else None
        vel = int(self._proto.Command.VEL)
        while not self._stop.is_set():
            try:
                data = src.recv(65536)
            except OSError:
                return
            if not data:
                return
            now = time.perf_counter()
            if parser is not None:
                parser.feed(data)
                for command in parser.commands():
                    if command.command == vel and isinstance(command.arg, int):
                        with self._lock:
                            self.vel_times.setdefault(command.arg, []).append(now)
            try:
                dst.sendall(data)
            except OSError:
                return


def _speeds(n: int) -> list[float]:
    """Distinct forward speeds (m/s, whole mm/s) so each message is identifiable."""
    return [0.050 + 0.001 * (i % 100) for i in range(n)]


def _measure(
    name: str, relay: TimestampingRelay, send: Callable[[int, float], None], n: int, rate_hz: float
) -> LatencyResult:
    period = 1.0 / rate_hz
    sent: list[tuple[float, int]] = []
    next_t = time.perf_counter()
    for i, v in enumerate(_speeds(n)):
        t0 = time.perf_counter()
        send(i + 1, v)
        sent.append((t0, round(v * 1000.0)))
        next_t += period
        time.sleep(max(0.0, next_t - time.perf_counter()))
    time.sleep(0.3)
    lat = [
        (t1 - t0) * 1e3
        for t0, mm in sent
        if (t1 := relay.first_after(mm, t0)) is not None and t1 - t0 < 1.0
    ]
    arr = np.asarray(lat) if lat else np.asarray([np.nan])
    return LatencyResult(
        name=name,
        p50_ms=float(np.percentile(arr, 50)),
        p99_ms=float(np.percentile(arr, 99)),
        max_ms=float(np.max(arr)),
        samples=len(lat),
        sent=n,
    )


def bench_teleop_latency(n: int = N_MESSAGES, rate_hz: float = RATE_HZ) -> list[LatencyResult]:
    """Measure teleop -> serial write latency through the console, and the driver baseline."""
    import uvicorn
    from websockets.sync.client import connect

    from server.app import create_app
    from server.config import Settings
    from server.hardware import build_sim, hardware_from_sim

    os.environ.pop("RETRACE_CONFIG", None)
    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(hardware="sim", routes_db=Path(tmp) / "routes_db")
        sim = build_sim(settings)
        upstream_port = int(sim.url.rsplit(":", 1)[1])
        relay = TimestampingRelay(upstream_port)
        from server.drivers.p3at.driver import P3atRobot

        sim.robot = P3atRobot(relay.url)  # the driver now writes through the relay
        hardware = hardware_from_sim(sim)
        app = create_app(settings, hardware=hardware, live_view=False)
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
        thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
        thread.start()
        try:
            deadline = time.monotonic() + 60
            while not server.started:
                if time.monotonic() > deadline or not thread.is_alive():
                    raise RuntimeError("console did not start for the teleop bench")
                time.sleep(0.05)
            results = []
            with connect(f"ws://127.0.0.1:{port}/ws/teleop?name=bench") as ws:
                json.loads(ws.recv())  # hello

                def send_ws(seq: int, v: float) -> None:
                    ws.send(json.dumps({"v": v, "w": 0.0, "seq": seq}))

                def drain() -> None:
                    with contextlib.suppress(Exception):
                        while True:
                            ws.recv(timeout=0)

                results.append(_measure("teleop WS -> serial write", relay, send_ws, n, rate_hz))
                drain()
                ws.send(json.dumps({"v": 0.0, "w": 0.0, "deadman": False}))
            time.sleep(0.6)
            robot = app.state.runtime.hardware.robot

            def send_direct(seq: int, v: float) -> None:
                del seq
                robot.set_velocity(v, 0.0)

            results.append(
                _measure(
                    "baseline: set_velocity -> serial write", relay, send_direct, n, 2 * rate_hz
                )
            )
            robot.stop()
            return results
        finally:
            server.should_exit = True
            thread.join(timeout=15)
            relay.close()


def bench_liveview_update_ms(updates: int = 40) -> float:
    """Median cost (ms) of one live-view update in the publisher thread: current panorama,
    references A and B, 11 ICC curves x 77 lags, a 40-state belief, pose and summary."""
    from server.services.telemetry import Telemetry
    from server.viz import LiveView

    rng = np.random.default_rng(0)
    view = LiveView(Telemetry(), rate_hz=1.0)
    view.start()
    try:
        lags = np.arange(-38.0, 39.0)
        times = []
        for k in range(updates):
            diag = {
                "icc_curves": rng.random((11, 77)).astype(np.float32),
                "lags_deg": lags,
                "ref_indices": np.arange(k, k + 11),
                "ref_a": k + 5, "ref_b": k + 6, "u": 0.4, "gate_a": True, "gate_b": True,
                "belief": rng.random(40), "state_distances_m": 0.07 * np.arange(40) + k,
                "theta_delta_rad": 0.01 * k, "sharp_turn": False,
            }  # fmt: skip
            changed = {
                "status": {"mode": "repeating", "localisation_confidence": 0.9},
                "pose": {"odom": {"x_m": 0.1 * k, "y_m": 0.0, "theta_rad": 0.0}, "truth": None},
                "panorama": rng.integers(0, 255, (70, 360), dtype=np.uint8),
                "references": {
                    "a": rng.integers(0, 255, (70, 196), dtype=np.uint8),
                    "b": rng.integers(0, 255, (70, 196), dtype=np.uint8),
                },
                "nav": {"t_s": 0.1 * k, "progress": k / updates, "diagnostics": diag},
            }
            t0 = time.perf_counter()
            with view.server.atomic():
                view._apply(changed)
            times.append((time.perf_counter() - t0) * 1e3)
        return float(np.median(times[3:]))
    finally:
        view.stop()


def teleop_benchmarks() -> dict[str, Any]:
    """`retrace bench` registry entry (`server.commands.bench.BENCHMARKS`)."""
    ws, direct = bench_teleop_latency()
    return {
        "teleop_p50_ms": round(ws.p50_ms, 3),
        "teleop_p99_ms": round(ws.p99_ms, 3),
        "teleop_samples": ws.samples,
        "liveview_update_ms": round(bench_liveview_update_ms(), 2),
        "baselines": {
            "set_velocity_p50_ms": round(direct.p50_ms, 3),
            "set_velocity_p99_ms": round(direct.p99_ms, 3),
        },
    }


def main() -> None:  # pragma: no cover - manual entry point
    print(json.dumps(teleop_benchmarks()))


if __name__ == "__main__":  # pragma: no cover
    main()
