"""README screenshots of the console while repeating (opt-in: RETRACE_SCREENSHOTS=1).

Teaches the first 20 m of the simulator's "short" route by scripted teleop on a 2x clock,
selects references, starts a run, opens the page with the 3-D view and saves
`docs/img/console-repeating.png` and `docs/img/live-view.png` (downscaled PNGs).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.web.conftest import serve_in_thread, stop_server

DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(
        os.environ.get("RETRACE_SCREENSHOTS") != "1", reason="set RETRACE_SCREENSHOTS=1"
    ),
]


def _save_small(png: bytes, path: Path, width: int) -> None:
    import cv2

    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    scale = width / image.shape[1]
    if scale < 1:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), image, [cv2.IMWRITE_PNG_COMPRESSION, 9])


def _prefix(points: Any, length_m: float) -> Any:
    pts = np.asarray(points, dtype=np.float64)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    keep = int(np.searchsorted(np.cumsum(seg), length_m)) + 2
    return pts[:keep]


@pytest.mark.timeout(600)
def test_screenshots_while_repeating(browser: Any, tmp_path: Path) -> None:
    from server.app import create_app
    from server.config import Settings
    from server.eval.scripted import teach_route
    from server.hardware import build_sim, hardware_from_sim

    settings = Settings(hardware="sim", routes_db=tmp_path / "routes_db")
    hardware = hardware_from_sim(build_sim(settings, time_scale=2.0))
    live = serve_in_thread(create_app(settings, hardware=hardware))
    try:
        runtime = live.runtime
        route = hardware.sim.world.routes["short"]  # type: ignore[union-attr]
        start = route.waypoints[0]
        runtime.sim_reset(float(start[0]), float(start[1]), 0.0, None)
        summary, _ = teach_route(runtime, "campus short (start)", _prefix(route.waypoints, 20))
        runtime.select_references(summary.route_id, 0.35, 5.0)
        runtime.sim_reset(float(start[0]), float(start[1]), 0.0, None)
        context = browser.new_context(viewport={"width": 1400, "height": 900})
        page = context.new_page()
        page.goto(live.url + "?view=1")
        page.frame_locator("#viser").get_by_text("current panorama").wait_for(timeout=90_000)
        run_id = runtime.start_run(summary.route_id, "zk").run_id
        deadline = time.monotonic() + 120
        page.evaluate(  # hide viser's "software WebGL" toast for the picture
            """() => { const d = document.getElementById('viser').contentDocument;
                const s = d.createElement('style');
                s.textContent = '.mantine-Notifications-root { display: none !important; }';
                d.head.appendChild(s); }"""
        )
        while runtime.get_run(run_id).progress < 0.35 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert runtime.get_run(run_id).state == "running"
        page.wait_for_function(  # the three GUI images (panorama, A, B) decoded
            """() => Array.from(document.getElementById('viser').contentDocument
                .querySelectorAll("img[src^='blob:']"))
                .filter((i) => i.complete && i.naturalWidth > 0).length >= 3""",
            timeout=60_000,
        )
        _save_small(page.screenshot(timeout=150_000), DOCS_IMG / "console-repeating.png", 1100)
        _save_small(
            page.locator("#viser").screenshot(timeout=150_000), DOCS_IMG / "live-view.png", 800
        )
        context.close()
        runtime.wait_run(run_id, timeout_s=120)
    finally:
        stop_server(live)
    assert (DOCS_IMG / "console-repeating.png").stat().st_size > 10_000
