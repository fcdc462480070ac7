"""With `--host 0.0.0.0` only the console's own port listens beyond loopback: the viser
server and the simulated robot's ARCOS port stay on 127.0.0.1 (reached from outside only
through the console, behind its token). Reads the process's listening sockets from /proc."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

pytestmark = pytest.mark.skipif(
    not Path("/proc/net/tcp").exists(), reason="needs Linux /proc to list listening sockets"
)
TOKEN = "bind-test-token-1234"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening(pid: int) -> set[tuple[str, int]]:
    """(address, port) of every TCP socket in LISTEN state that process `pid` holds."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = set()
    for table, family in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state != "0A" or inode not in inodes:
                continue
            hex_addr, hex_port = local.split(":")
            raw = bytes.fromhex(hex_addr)
            if family == socket.AF_INET:
                address = socket.inet_ntop(family, raw[::-1])
            else:  # four little-endian 32-bit words
                words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
                address = socket.inet_ntop(family, words)
            out.add((address, int(hex_port, 16)))
    return out


def test_only_the_console_port_listens_beyond_loopback(tmp_path: Path) -> None:
    port = _free_port()
    env = {
        **os.environ,
        "RETRACE_ROUTES_DB": str(tmp_path / "db"),
        "RETRACE_SERVER__TOKEN": TOKEN,
    }
    env.pop("RETRACE_CONFIG", None)
    command = [sys.executable, "-m", "server", "serve", "--sim", "--host", "0.0.0.0"]
    process = subprocess.Popen(
        [*command, "--port", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60.0
        status = None
        while time.monotonic() < deadline:
            try:
                status = httpx.get(
                    f"http://127.0.0.1:{port}/api/status",
                    headers={"Authorization": f"Bearer {TOKEN}"},
                    timeout=2.0,
                )
                if status.status_code == 200 and status.json().get("viser_path"):
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        assert status is not None and status.status_code == 200
        sockets = _listening(process.pid)
        beyond = {(a, p) for a, p in sockets if a not in ("127.0.0.1", "::1")}
        assert beyond == {("0.0.0.0", port)}, sockets
        assert len(sockets) >= 3, sockets  # the console, viser and the simulated robot's ARCOS
        anonymous = httpx.get(f"http://127.0.0.1:{port}/api/status", timeout=5.0)
        assert anonymous.status_code == 401  # beyond loopback a token is always needed
    finally:
        process.terminate()
        process.wait(timeout=20)
