"""The teleop bench's wire probe: a TCP relay in a process of its own that timestamps VELs.

``python -m server.commands.bench_relay UPSTREAM_PORT`` listens on an ephemeral 127.0.0.1
port (printed as the first line on stdout), forwards every byte between its client (the
driver) and `UPSTREAM_PORT` (the simulated robot) and decodes what the client writes with
the driver's own protocol module. Each line read on stdin asks for the arrivals so far: one
JSON line ``{"<mm/s>": [t_s, ...]}``, the `monotonic_s()` time of every VEL command's arrival.

An arrival is the kernel's receive time of the bytes on the relay's socket
(`SO_TIMESTAMPNS`; of the newest segment when one read takes several, an upper bound for
the older ones), so neither the console's GIL nor the relay's own scheduling on a loaded
machine counts as latency of the driver: in the console's process the relay's reader thread
woke up several ms late behind the console's threads, and as a process of its own up to
~180 ms late on a loaded 2-core VM. Without kernel timestamps: the time the read returned.
"""

from __future__ import annotations

import json
import socket
import struct
import sys
import threading
import time

from server.drivers.p3at import protocol as proto

#: `SO_TIMESTAMPNS` on Linux (the socket module does not name it).
SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("qq")


def monotonic_s() -> float:
    """CLOCK_MONOTONIC (s): one clock for every process on the machine (Linux)."""
    return time.clock_gettime(time.CLOCK_MONOTONIC)


def enable_rx_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp received data (`SO_TIMESTAMPNS`); False if it cannot."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def recv_stamped(sock: socket.socket, bufsize: int = 65536) -> tuple[bytes, float, bool]:
    """Read from `sock`; returns the data, its arrival (`monotonic_s()` s) and whether that is
    the kernel's receive stamp (else: now). The kernel turns stamping on a few ms after the
    first socket asks (a deferred work item), so the first reads may go unstamped."""
    data, ancillary, _flags, _addr = sock.recvmsg(bufsize, socket.CMSG_SPACE(_TIMESPEC.size))
    for level, kind, payload in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            sec, nsec = _TIMESPEC.unpack(payload[: _TIMESPEC.size])
            return data, sec + nsec * 1e-9 + realtime_to_monotonic_s(), True
    return data, monotonic_s(), False


def realtime_to_monotonic_s() -> float:
    """CLOCK_MONOTONIC - CLOCK_REALTIME now (s), from readings at most 50 us apart (the
    kernel's receive stamps are CLOCK_REALTIME)."""
    best = (float("inf"), 0.0)
    for _ in range(5):
        before = time.clock_gettime(time.CLOCK_REALTIME)
        mono = monotonic_s()
        after = time.clock_gettime(time.CLOCK_REALTIME)
        best = min(best, (after - before, mono - 0.5 * (before + after)))
        if best[0] < 50e-6:
            break
    return best[1]


class VelRecorder:
    """Decodes the driver's bytes; keeps the arrival times (s) of each VEL argument (mm/s)."""

    def __init__(self) -> None:
        self._parser = proto.CommandParser()
        self._lock = threading.Lock()
        self.vel_times: dict[int, list[float]] = {}

    def feed(self, data: bytes, now_s: float) -> None:
        self._parser.feed(data)
        vel = int(proto.Command.VEL)
        for command in self._parser.commands():
            if command.command == vel and isinstance(command.arg, int):
                with self._lock:
                    self.vel_times.setdefault(command.arg, []).append(now_s)

    def snapshot(self) -> dict[int, list[float]]:
        with self._lock:
            return {mm: list(times) for mm, times in self.vel_times.items()}


def _pump(src: socket.socket, dst: socket.socket, recorder: VelRecorder | None) -> None:
    while True:
        try:
            data, now, _ = recv_stamped(src)
        except OSError:
            return
        if not data:
            return
        if recorder is not None:
            recorder.feed(data, now)
        try:
            dst.sendall(data)
        except OSError:
            return


def serve(upstream_port: int, recorder: VelRecorder) -> socket.socket:
    """Listen on 127.0.0.1 (ephemeral port) and relay each client to `upstream_port`."""
    listener = socket.create_server(("127.0.0.1", 0))
    enable_rx_timestamps(listener)  # now: the kernel turns stamping on a little later

    def accept() -> None:
        while True:
            try:
                client, _ = listener.accept()
            except OSError:
                return
            upstream = socket.create_connection(("127.0.0.1", upstream_port))
            for sock in (client, upstream):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            enable_rx_timestamps(client)
            for args in ((client, upstream, recorder), (upstream, client, None)):
                threading.Thread(target=_pump, args=args, daemon=True).start()

    threading.Thread(target=accept, name="bench-relay", daemon=True).start()
    return listener


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    recorder = VelRecorder()
    listener = serve(int(args[0]), recorder)
    print(listener.getsockname()[1], flush=True)
    for _ in sys.stdin:
        snapshot = recorder.snapshot()
        print(json.dumps({str(mm): times for mm, times in snapshot.items()}), flush=True)


if __name__ == "__main__":
    main()
