"""The Camera panel in real headless Chromium against the console on the simulator:
live frame with the overlays, nudges, Fit, Check by turning, Save (used without restart)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from server.formats import read_camera_model
from tests.web.conftest import LiveConsole, _require_browser, serve_in_thread, stop_server

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def camera_console(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveConsole]:
    """The console on the simulator, with a camera file named in the settings."""
    _require_browser()
    from server.app import create_app
    from server.config import CameraSettings, Settings

    os.environ.pop("RETRACE_CONFIG", None)
    folder: Path = tmp_path_factory.mktemp("camera-web")
    settings = Settings(
        hardware="sim",
        routes_db=folder / "routes_db",
        camera=CameraSettings(camera_file=folder / "camera.toml"),
    )
    live = serve_in_thread(create_app(settings))
    yield live
    stop_server(live)


@pytest.fixture
def page(browser: Any, camera_console: LiveConsole) -> Iterator[Any]:
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    pg = context.new_page()
    pg.goto(camera_console.url + "?view=0")
    pg.click("#camera-details summary")
    pg.wait_for_function("window.retraceCamera.frameLoads > 0 && window.retraceCamera.draft")
    pg.wait_for_function("document.getElementById('camera-pano').naturalWidth === 360")
    yield pg
    context.close()


def _value(pg: Any, field: str) -> float:
    return float(pg.input_value(f"#camera-{field}"))


def _pixel(pg: Any, x_px: float, y_px: float) -> list[int]:
    """RGBA of the overlay canvas at raw-image pixel (x, y)."""
    return pg.evaluate(
        """([x, y]) => {
          const c = document.getElementById('camera-raw');
          const s = c.width / window.retraceCamera.frameShape[1];
          return Array.from(c.getContext('2d').getImageData(Math.round(x * s),
                            Math.round(y * s), 1, 1).data);
        }""",
        [x_px, y_px],
    )


def test_panel_shows_the_frame_with_overlays_and_nudges(page: Any) -> None:
    assert _value(page, "cx") == 322.0 and _value(page, "r1") == 210.0
    assert _pixel(page, 322, 242)[:3] == [118, 255, 3]  # the green centre marker
    loads = page.evaluate("window.retraceCamera.panoramaLoads")
    for _ in range(3):
        page.click("#camera-nudges button[title='centre right']")
    page.click("#camera-nudges button[title='outer smaller']")
    assert _value(page, "cx") == 325.0 and _value(page, "r1") == 209.0
    assert _pixel(page, 325, 242)[:3] == [118, 255, 3]  # the marker moved with the centre
    page.wait_for_function(f"window.retraceCamera.panoramaLoads > {loads}")  # preview follows
    # a click on the frame, to the left of the centre, marks "ahead" there (180 deg)
    box = page.locator("#camera-raw").bounding_box()
    page.mouse.click(box["x"] + box["width"] * 0.1, box["y"] + box["height"] * 242 / 480)
    assert abs(_value(page, "fwd") - 180.0) < 3.0
    page.fill("#camera-fwd", "90")
    page.dispatch_event("#camera-fwd", "change")
    assert page.evaluate("window.retraceCamera.draft.forward_deg") == 90.0
    # drag the centre marker 20 raw px to the left
    s = box["width"] / 640
    x0, y0 = box["x"] + 325 * s, box["y"] + 242 * s
    page.mouse.move(x0, y0)
    page.mouse.down()
    page.mouse.move(x0 - 10 * s, y0, steps=3)
    page.mouse.move(x0 - 20 * s, y0, steps=3)
    page.mouse.up()
    assert abs(_value(page, "cx") - 305.0) <= 1.0 and abs(_value(page, "cy") - 242.0) <= 1.0
    assert page.evaluate("window.retraceCamera.draft.forward_deg") == 90.0  # not moved


def test_fit_check_and_save(page: Any, camera_console: LiveConsole) -> None:
    page.click("#camera-fit")
    page.wait_for_function("document.getElementById('camera-message').textContent.startsWith('fit:')")
    assert abs(_value(page, "cx") - 322.0) <= 1.0 and abs(_value(page, "cy") - 242.0) <= 1.0
    assert abs(_value(page, "r0") - 53.5) <= 2.0 and abs(_value(page, "r1") - 218.5) <= 2.0

    page.uncheck("#camera-cw")  # the wrong bearing sign
    page.dispatch_event("#camera-cw", "change")
    page.fill("#camera-turn", "25")
    page.click("#camera-check")
    page.wait_for_function(
        "document.getElementById('camera-check-result').textContent.includes('deg')",
        timeout=30000,
    )
    assert "WRONG" in page.text_content("#camera-check-result")
    page.click("#camera-apply")
    assert page.is_checked("#camera-cw")

    page.click("#camera-save")
    page.wait_for_function(
        "document.getElementById('camera-message').textContent.startsWith('saved')"
    )
    saved = read_camera_model(camera_console.app.state.settings.camera.camera_file)
    assert saved.bearing_clockwise is True and abs(saved.center_px[0] - 322.0) <= 1.0
    assert camera_console.runtime.camera_model() == saved  # the console uses it, no restart
    page.screenshot(path=str(Path(os.environ.get("RETRACE_SHOTS", "/tmp")) / "camera-panel.png"))
