"""A real uvicorn server for the console in a thread, on an ephemeral loopback port.

Used by the browser tests and by the API tests whose subject is the transport (WebSockets
over TCP, a client that goes away): no TestClient in between.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass
class LiveConsole:
    """The console served by uvicorn on an ephemeral loopback port, in a thread."""

    app: Any
    server: Any
    thread: threading.Thread
    port: int

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    @property
    def runtime(self) -> Any:
        return self.app.state.runtime


def serve_in_thread(app: Any) -> LiveConsole:
    """Start uvicorn for `app` on 127.0.0.1:<ephemeral> in a daemon thread."""
    import uvicorn

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    config = uvicorn.Config(app, log_level="warning", lifespan="on", timeout_graceful_shutdown=2)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60.0
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the console did not start")
        time.sleep(0.05)
    return LiveConsole(app=app, server=server, thread=thread, port=port)


def stop_server(console: LiveConsole) -> None:
    console.server.should_exit = True
    console.thread.join(timeout=15.0)


@contextmanager
def sim_console(data_dir: Path, *, api_rate_per_s: float | None = None) -> Iterator[LiveConsole]:
    """The console on the simulator (no live view) with its data in `data_dir`, served by
    uvicorn on loopback for the duration of the block; `api_rate_per_s` sets its REST rate
    limit (`server.api_rate_per_s`, burst alike) instead of the default."""
    from server.app import create_app
    from server.config import ServerSettings, Settings

    os.environ.pop("RETRACE_CONFIG", None)
    server = ServerSettings()
    if api_rate_per_s is not None:
        burst = max(1, math.ceil(api_rate_per_s))
        server = ServerSettings(api_rate_per_s=api_rate_per_s, api_burst=burst)
    settings = Settings(hardware="sim", routes_db=data_dir, server=server)
    console = serve_in_thread(create_app(settings, live_view=False))
    try:
        yield console
    finally:
        stop_server(console)
