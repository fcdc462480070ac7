"""Browser-test fixtures: the console on the simulator in an in-process uvicorn, real Chromium.

Chromium is Debian's (`/usr/bin/chromium`, package `chromium`), driven by the playwright
Python package; `playwright install` is never needed. Without Chromium the browser tests
skip with a message naming the package, except on CI (`CI=true`), where they fail.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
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


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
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
