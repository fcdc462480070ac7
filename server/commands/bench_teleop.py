"""`retrace bench` entry: teleop message -> serial write latency on loopback.

The whole console runs in-process as `retrace serve --sim` does, without the live view
(uvicorn on an ephemeral 127.0.0.1 port, the real `Runtime`, the simulated robot behind the
real P3-AT driver over TCP, with the simulator's settings). A relay between the driver and
the simulated robot's ARCOS port (`server.commands.bench_relay`: a process of its own, so it
adds no thread to the console's GIL, stamping arrivals with the kernel's receive time, so
its own scheduling does not count) decodes every byte the driver writes with the driver's
own protocol module; a WebSocket client sends `{"v", "w",
"seq"}` on `/ws/teleop` at 20 Hz, each with a distinct speed, and the latency of a message is
the time from just before `send()` to the arrival of the first VEL command carrying that
speed (mm/s) at the relay. Both ends read CLOCK_MONOTONIC (`bench_relay.monotonic_s`), one
clock for both processes.

Baseline measured in the same run, at the same rate: `P3atRobot.set_velocity()` called
directly -> the same relay (the driver and loopback alone, without the WebSocket, API and
runtime). A message whose VEL has not arrived 1 s after it was sent counts as 1 s (a lower
bound) and is reported in `*_lost`. The percentiles are of 100 messages: p99 is the
second-slowest, so a single stall of the machine shows in it; compare medians over runs.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from server.commands.bench_relay import monotonic_s

if TYPE_CHECKING:
    from server.drivers.p3at.driver import P3atRobot

#: Commands per measurement and their rate (the page sends 20 Hz).
N_MESSAGES = 100
RATE_HZ = 20.0
#: A VEL that has not arrived this long (s) after its message counts as lost.
WINDOW_S = 1.0


@dataclass(frozen=True, slots=True)
class LatencyResult:
    """Latency percentiles (ms) of one path, and how many samples matched."""

    name: str
    p50_ms: float
    p99_ms: float
    max_ms: float
    samples: int
    sent: int

    @property
    def lost(self) -> int:
        """Messages whose VEL did not arrive within `WINDOW_S` (counted as `WINDOW_S`)."""
        return self.sent - self.samples

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "p50_ms": self.p50_ms,
            "p99_ms": self.p99_ms,
            "max_ms": self.max_ms,
            "samples": self.samples,
            "sent": self.sent,
        }


class RelayProcess:
    """The wire probe (`server.commands.bench_relay`) in a child process.

    `collect()` fetches the arrivals so far; `first_after(mm_s, t0)` is the first arrival
    (CLOCK_MONOTONIC s) of a VEL with that argument at or after `t0`, from the last collect.
    """

    def __init__(self, upstream_port: int) -> None:
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "server.commands.bench_relay", str(upstream_port)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self._proc.stdout is not None and self._proc.stdin is not None
        self._stdin, self._stdout = self._proc.stdin, self._proc.stdout
        line = self._stdout.readline()
        if not line.strip().isdigit():
            self.close()
            raise RuntimeError("the bench relay did not start")
        self.port = int(line)
        self.vel_times: dict[int, list[float]] = {}

    @property
    def url(self) -> str:
        return f"socket://127.0.0.1:{self.port}"

    def collect(self) -> None:
        self._stdin.write("dump\n")
        self._stdin.flush()
        raw = json.loads(self._stdout.readline())
        self.vel_times = {int(mm): [float(t) for t in times] for mm, times in raw.items()}

    def first_after(self, mm_s: int, t0: float) -> float | None:
        later = [t for t in self.vel_times.get(mm_s, []) if t >= t0]
        return min(later) if later else None

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._stdin.close()
        self._proc.kill()
        self._proc.wait(timeout=5)


def driver_via(url: str, like: P3atRobot) -> P3atRobot:
    """A driver on `url` with the settings of `like` (the simulator's: its link timeout and
    its clock; the real robot's 0.5 s on the wall clock alone dropped the link whenever a
    loaded VM paused the lockstep loop)."""
    from server.drivers.p3at.driver import P3atRobot

    turn_accel = like.turn_accel_radps2
    return P3atRobot(
        url,
        baudrate=like.baudrate,
        max_speed_mps=like.max_speed_mps,
        max_turn_rate_dps=math.degrees(like.max_turn_rate_radps),
        accel_mps2=like.accel_mps2,
        turn_accel_dps2=None if turn_accel is None else math.degrees(turn_accel),
        link_timeout_s=like.link_timeout_s,
        keepalive_s=like.keepalive_s,
        sync_timeout_s=like.sync_timeout_s,
        sync_attempts=like.sync_attempts,
        sonar=like.sonar_enabled,
        close_delay_s=like.close_delay_s,
        clock=like.clock,
    )


def _speeds(n: int) -> list[float]:
    """Distinct forward speeds (m/s, whole mm/s) so each message is identifiable."""
    return [0.050 + 0.001 * (i % 100) for i in range(n)]


def _measure(
    name: str, relay: RelayProcess, send: Callable[[int, float], None], n: int, rate_hz: float
) -> LatencyResult:
    period = 1.0 / rate_hz
    sent: list[tuple[float, int]] = []
    next_t = monotonic_s()
    for i, v in enumerate(_speeds(n)):
        t0 = monotonic_s()
        send(i + 1, v)
        sent.append((t0, round(v * 1000.0)))
        next_t += period
        now = monotonic_s()
        if next_t < now:  # fell behind (a stall): no burst to catch up, as a page's timer
            next_t = now
        time.sleep(next_t - now)
    time.sleep(0.3)
    relay.collect()
    lat = [
        (t1 - t0) * 1e3
        for t0, mm in sent
        if (t1 := relay.first_after(mm, t0)) is not None and t1 - t0 < WINDOW_S
    ]
    arr = np.asarray(lat + [WINDOW_S * 1e3] * (n - len(lat)))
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
        relay = RelayProcess(upstream_port)
        sim.robot = driver_via(relay.url, sim.robot)  # the driver now writes through the relay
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
            # acks are read only at the end: an unbounded queue keeps the client answering pings
            url = f"ws://127.0.0.1:{port}/ws/teleop?name=bench"
            with connect(url, max_queue=None) as ws:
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
                    "baseline: set_velocity -> serial write", relay, send_direct, n, rate_hz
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
        "teleop_lost": ws.lost,
        "liveview_update_ms": round(bench_liveview_update_ms(), 2),
        "baselines": {
            "set_velocity_p50_ms": round(direct.p50_ms, 3),
            "set_velocity_p99_ms": round(direct.p99_ms, 3),
            "set_velocity_lost": direct.lost,
        },
    }


def main() -> None:  # pragma: no cover - manual entry point
    print(json.dumps(teleop_benchmarks()))


if __name__ == "__main__":  # pragma: no cover
    main()
