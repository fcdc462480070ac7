"""Browser-test fixtures: the console on the simulator in an in-process uvicorn, real Chromium.

Chromium is Debian's (`/usr/bin/chromium`, package `chromium`), driven by the playwright
Python package; `playwright install` is never needed. Without Chromium the browser tests
skip with a message naming the package, except on CI (`CI=true`), where they fail.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.live_server import LiveConsole, serve_in_thread, stop_server

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]


def _require_browser() -> None:
    missing = []
    if not (os.path.exists(CHROMIUM) or shutil.which("chromium")):
        missing.append("Chromium (Debian package `chromium`: apt-get install -y chromium)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("the Python package `playwright` (pip install playwright)")
    if not missing:
        return
    message = "browser tests need " + " and ".join(missing)
    if os.environ.get("CI") == "true":
        pytest.fail(message + " (CI=true: missing Chromium is an error)")
    pytest.skip(message)


@pytest.fixture(scope="package")
def browser() -> Iterator[Any]:
    """Headless Chromium, shared by the browser tests. Package scope, not session: the sync
    Playwright API keeps its event loop marked running in the main thread while it is open,
    so a later test of the same worker process that calls `asyncio.run` would fail."""
    _require_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


@pytest.fixture(scope="module")
def console(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveConsole]:
    """The console on the simulator (real Runtime, sim hardware, real-time clock)."""
    _require_browser()
    from server.app import create_app
    from server.config import Settings

    os.environ.pop("RETRACE_CONFIG", None)
    data: Path = tmp_path_factory.mktemp("web") / "routes_db"
    app = create_app(Settings(hardware="sim", routes_db=data))
    live = serve_in_thread(app)
    yield live
    stop_server(live)


@dataclass
class Command:
    t: float  # time.monotonic() when the robot driver was called
    kind: str  # "velocity", "stop" or "estop"
    v: float
    w: float
    wall: float = 0.0  # time.time() of the same call (to compare with the page's clock)

    @property
    def is_stop(self) -> bool:
        return self.kind != "velocity" or (self.v == 0.0 and self.w == 0.0)


class CommandLog:
    """Records every command the console sends to the robot driver (the server side of the
    page's teleop: what the server received and acted on), with monotonic timestamps."""

    def __init__(self, robot: Any) -> None:
        self.robot = robot
        self.commands: list[Command] = []
        self._lock = threading.Lock()

    def _wrap(self, name: str, kind: str) -> None:
        original = getattr(self.robot, name)

        def wrapper(*args: float) -> Any:
            v, w = (float(args[0]), float(args[1])) if len(args) >= 2 else (0.0, 0.0)
            with self._lock:
                self.commands.append(Command(time.monotonic(), kind, v, w, time.time()))
            return original(*args)

        setattr(self.robot, name, wrapper)

    def __enter__(self) -> CommandLog:
        self._wrap("set_velocity", "velocity")
        self._wrap("stop", "stop")
        self._wrap("estop", "estop")
        return self

    def __exit__(self, *exc: object) -> None:
        for name in ("set_velocity", "stop", "estop"):
            self.robot.__dict__.pop(name, None)

    def snapshot(self) -> list[Command]:
        with self._lock:
            return list(self.commands)

    def first_stop_after(self, t0: float) -> Command | None:
        """The first stop command at or after `t0` (monotonic), or None."""
        for c in self.snapshot():
            if c.t >= t0 and c.is_stop:
                return c
        return None

    def moving_between(self, t0: float, t1: float) -> list[Command]:
        return [c for c in self.snapshot() if t0 <= c.t <= t1 and not c.is_stop]


@contextlib.contextmanager
def cpu_load(processes: int = 2, max_s: float = 60.0) -> Iterator[list[subprocess.Popen[bytes]]]:
    """Busy-loop subprocesses beside the test (each ends by itself after `max_s`)."""
    code = f"import time\nend = time.monotonic() + {max_s}\nwhile time.monotonic() < end: pass\n"
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(processes)]
    try:
        yield procs
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait(timeout=10)


#: A standard-mapping gamepad for headless Chromium (which has none): mutate `window.__pad`.
GAMEPAD_INIT = """
window.__pad = {id: "test pad", index: 0, connected: true, mapping: "standard",
  axes: [0, 0, 0, 0], buttons: Array.from({length: 17}, () => ({pressed: false, value: 0}))};
navigator.getGamepads = () => [window.__pad];
"""

PHONE = {"width": 390, "height": 844}
DESKTOP = {"width": 1400, "height": 900}


def open_page(
    browser: Any,
    console: LiveConsole,
    *,
    view: bool = False,
    viewport: dict[str, int] | None = None,
) -> tuple[Any, Any]:
    """A new browser context and the console page in it, with its teleop socket ready."""
    context = browser.new_context(viewport=viewport or DESKTOP)
    page = context.new_page()
    page.goto(console.url + ("?view=1" if view else "?view=0"))
    page.locator("#teleop-state[data-ready='1']").wait_for(timeout=15_000)
    return context, page


def sim_start_pose(console: LiveConsole) -> tuple[float, float, float]:
    """(x_m, y_m, theta_deg) at the start of the simulator's "short" route, facing along it."""
    import numpy as np

    route = console.runtime.hardware.sim.world.routes["short"]
    start = np.asarray(route.waypoints[0], dtype=float)
    ahead = np.asarray(route.waypoints[1], dtype=float) - start
    return float(start[0]), float(start[1]), math.degrees(math.atan2(ahead[1], ahead[0]))


def put_at_start(console: LiveConsole) -> None:
    console.runtime.sim_reset(*sim_start_pose(console), None)
    time.sleep(0.3)


def teach_straight(console: LiveConsole, name: str, length_m: float) -> int:
    """Teach a straight route of `length_m` from `sim_start_pose` by scripted teleop (no
    references selected); returns its id."""
    from server.eval.scripted import teach_route

    x, y, th = sim_start_pose(console)
    heading = math.radians(th)
    points = [(x, y), (x + length_m * math.cos(heading), y + length_m * math.sin(heading))]
    put_at_start(console)
    summary, _ = teach_route(console.runtime, name, points)
    assert summary.length_m > 0.7 * length_m, summary
    time.sleep(0.6)  # the scripted teleop's hold on teleop lapses
    return summary.route_id
