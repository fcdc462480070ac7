"""The operator page in real headless Chromium against the console on the simulator.

Each test drives the page like an operator (keyboard, forms, buttons) and asserts on the
simulator's ground truth or on what the page shows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.web.conftest import GAMEPAD_INIT, LiveConsole

pytestmark = pytest.mark.browser

DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"


def _truth(console: LiveConsole) -> tuple[float, float, float]:
    pose = console.runtime.sim_truth()
    return pose.x_m, pose.y_m, pose.theta_rad


def _wait_until_still(
    console: LiveConsole, *, window_s: float = 0.1, timeout_s: float = 3.0
) -> float:
    """Wall time (monotonic) at which the true pose stopped changing (< 1 mm, < 0.05 deg
    over `window_s`)."""
    samples: list[tuple[float, tuple[float, float, float]]] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        samples.append((time.monotonic(), _truth(console)))
        t_now = samples[-1][0]
        for t0, p0 in samples:
            if t_now - t0 < window_s:
                break
            if all(
                math.hypot(p[0] - p0[0], p[1] - p0[1]) < 1e-3 and abs(p[2] - p0[2]) < 1e-3
                for t, p in samples
                if t >= t0
            ):
                return t0
        time.sleep(0.01)
    raise AssertionError("the robot did not come to rest")


def _open(browser: Any, console: LiveConsole, *, view: bool) -> tuple[Any, Any]:
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    pg = context.new_page()
    pg.goto(console.url + ("" if view else "?view=0"))
    return context, pg


@pytest.fixture
def page(browser: Any, console: LiveConsole) -> Iterator[Any]:
    """The console page with the 3-D view off: software-rendered in headless Chromium it
    costs CPU these tests do not need (test_teleop_browser drives with it on, under load)."""
    context, pg = _open(browser, console, view=False)
    pg.locator("#teleop-state[data-ready='1']").wait_for(timeout=10_000)
    pg.locator("#status-mode").filter(has_text="idle").wait_for(timeout=10_000)
    yield pg
    context.close()
    # the next test starts from rest, with teleop free
    deadline = time.monotonic() + 3.0
    while console.runtime.status().teleop_holder is not None and time.monotonic() < deadline:
        time.sleep(0.05)


def _set_speed(page: Any, mps: float) -> None:
    page.locator("#speed-limit").evaluate(
        "(el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }", str(mps)
    )
    page.locator("body").click(position={"x": 5, "y": 200})  # focus back on the page


@pytest.mark.serial
def test_holding_w_drives_and_releasing_stops_within_half_a_second(
    page: Any, console: LiveConsole
) -> None:
    _set_speed(page, 0.2)
    start = _truth(console)
    page.keyboard.down("w")
    time.sleep(1.2)
    moving = _truth(console)
    page.keyboard.up("w")
    released = time.monotonic()
    # it moved forward (heading direction), not sideways
    dx, dy = moving[0] - start[0], moving[1] - start[1]
    forward = dx * math.cos(start[2]) + dy * math.sin(start[2])
    assert forward > 0.05, f"robot moved only {forward:.3f} m forward while W was held"
    stopped = _wait_until_still(console)
    assert stopped - released < 0.5, f"stopped {stopped - released:.2f} s after release"


@pytest.mark.serial
def test_closing_the_page_while_driving_stops_the_robot(page: Any, console: LiveConsole) -> None:
    _set_speed(page, 0.2)
    before = _truth(console)
    page.keyboard.down("a")  # turn on the spot: stays clear of obstacles
    time.sleep(1.0)
    turning = _truth(console)
    assert abs(turning[2] - before[2]) > math.radians(5), "robot did not turn while A was held"
    page.close()
    closed = time.monotonic()
    stopped = _wait_until_still(console)
    assert stopped - closed < 0.5, f"stopped {stopped - closed:.2f} s after the page closed"


@pytest.mark.slow
@pytest.mark.serial
def test_gamepad_drives_only_while_the_enable_button_is_held(
    browser: Any, console: LiveConsole
) -> None:
    context = browser.new_context(viewport={"width": 1200, "height": 800})
    context.add_init_script(GAMEPAD_INIT)
    page = context.new_page()
    try:
        page.goto(console.url + "?view=0")
        page.locator("#teleop-state[data-ready='1']").wait_for(timeout=10_000)
        before = _truth(console)
        page.evaluate("window.__pad.axes[1] = -1.0")  # stick fully forward, LB not held
        time.sleep(0.8)
        idle = _truth(console)
        assert math.hypot(idle[0] - before[0], idle[1] - before[1]) < 0.005
        assert page.evaluate("window.retrace.sent") == 0
        page.evaluate("window.__pad.buttons[4].pressed = true")  # LB: the enable button
        time.sleep(1.2)
        moved = _truth(console)
        assert math.hypot(moved[0] - idle[0], moved[1] - idle[1]) > 0.05
        page.evaluate("window.__pad.buttons[4].pressed = false")
        released = time.monotonic()
        stopped = _wait_until_still(console)
        assert stopped - released < 0.5 + 0.7  # deceleration from the 0.4 m/s default limit
    finally:
        context.close()


@pytest.mark.slow
@pytest.mark.serial  # 5 s of keyboard teleop on the wall clock: beside a busy core it drove < 1 m
def test_teach_select_references_and_repeat_to_100_percent(page: Any, console: LiveConsole) -> None:
    runtime = console.runtime
    runtime.sim_reset(0.0, 0.0, 0.0, None)
    _wait_until_still(console)
    _set_speed(page, 0.5)
    page.fill("#teach-name", "browser route")
    page.click("#teach-start")
    page.locator("#status-mode").filter(has_text="teaching").wait_for(timeout=5_000)
    page.locator("body").click(position={"x": 5, "y": 200})
    page.keyboard.down("w")
    time.sleep(5.0)
    page.keyboard.up("w")
    _wait_until_still(console)
    page.click("#teach-stop")
    page.locator("#teach-message").filter(has_text="frames").wait_for(timeout=10_000)
    teach_text = page.locator("#teach-message").text_content()
    route_id = int(teach_text.split(":")[0].split()[-1])
    assert runtime.get_route(route_id).length_m > 1.0, teach_text
    assert "Next: Select references" in teach_text  # the message names the next step
    assert page.input_value("#teach-name") == ""  # the next route gets a name of its own
    row = page.locator(f"tr[data-route-id='{route_id}']")
    row.wait_for(timeout=5_000)

    page.locator("#references-route").select_option(str(route_id))
    page.click("#references-select")
    page.locator("#references-result").filter(has_text="references,").wait_for(timeout=20_000)
    result_text = page.locator("#references-result").text_content()
    count = int(result_text.split()[0])
    assert count >= 2
    assert "0 sharp turns (0 references in them)" in result_text  # driven straight ahead
    row.locator(".route-refs").filter(has_text=str(count)).wait_for(timeout=5_000)

    runtime.sim_reset(0.0, 0.0, 0.0, None)  # back to the route start
    _wait_until_still(console)
    row.locator(".route-run").click()
    page.locator("#status-mode").filter(has_text="repeating").wait_for(timeout=10_000)
    run_id = runtime.status().active_run_id
    assert run_id is not None
    try:
        page.locator("#run-progress-text").filter(has_text="100 %").wait_for(timeout=45_000)
    except Exception as error:
        raise AssertionError(f"run did not complete: {runtime.get_run(run_id)}") from error
    info = runtime.get_run(run_id)
    assert info.state == "completed" and info.stop_reason is None
    page.locator(f"#runs-table tr[data-run-id='{run_id}'] .run-state").filter(
        has_text="completed"
    ).wait_for(timeout=10_000)
    end = _truth(console)
    assert end[0] > 1.0, f"the repeat ended at x = {end[0]:.2f} m"

    # the run's trajectory: picked in the history, plotted over the taught route
    page.locator(f"#runs-table tr[data-run-id='{run_id}']").click()
    page.locator("#trajectory-message").filter(has_text="steps on route").wait_for(timeout=10_000)
    points = page.locator("#trajectory-top polyline.run-path").get_attribute("points") or ""
    assert len(points.split()) == len(runtime.store.run_samples(run_id, images=False))
    assert page.locator("#trajectory-top polyline.taught").count() == 1
    assert page.locator("#trajectory-lateral polyline.lateral").count() == 1
    assert page.locator("#trajectory-peak .stop-mark").count() >= 1  # the stop is marked
    href = page.locator("#trajectory-mcap").get_attribute("href")
    assert href == f"api/runs/{run_id}/export.mcap"
    assert page.request.get(console.url + href).body()[:5] == b"\x89MCAP"


@pytest.mark.slow
def test_the_live_view_renders_a_non_blank_scene(browser: Any, console: LiveConsole) -> None:
    import cv2

    context, page = _open(browser, console, view=True)
    try:
        frame = page.frame_locator("#viser")
        frame.get_by_text("current panorama").wait_for(timeout=60_000)
        frame.locator("canvas").first.wait_for(timeout=60_000)
        view = console.app.state.live_view
        assert view.server.get_clients(), "the viser client did not connect through the proxy"
        # a screenshot of the 3-D part of the view (the GUI panel is docked on the right),
        # without viser's "software WebGL" toast, which alone would add pixel variance
        page.evaluate(
            """() => { const d = document.getElementById('viser').contentDocument;
                const s = d.createElement('style');
                s.textContent = '.mantine-Notifications-root { display: none !important; }';
                d.head.appendChild(s); }"""
        )
        time.sleep(0.5)
        box = page.locator("#viser").bounding_box()
        assert box is not None
        clip = {"x": box["x"], "y": box["y"], "width": box["width"] * 0.6, "height": box["height"]}
        png = page.screenshot(clip=clip, timeout=60_000)
        image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
        assert image is not None and image.size > 10_000
        assert float(image.std()) > 8.0, f"the 3-D view looks blank (std {image.std():.2f})"
        # GUI images arrive as blob: <img> elements (current panorama, references A and B)
        assert frame.locator("img[src^='blob:']").count() >= 1
    finally:
        context.close()


def test_a_recorded_drive_uploaded_on_the_page_becomes_a_route(
    page: Any, console: LiveConsole, tmp_path: Path
) -> None:
    from server.formats import read_camera_model
    from server.sim.conditions import TEACHING_CONDITION, condition
    from server.sim.hardware import SIM_CAMERA_FILE
    from tests.server.services import bags

    sim = console.runtime.hardware.sim
    drive = bags.render_drive(
        sim.world, read_camera_model(SIM_CAMERA_FILE), condition(TEACHING_CONDITION),
        length_m=2.0, step_m=0.2, panoramas=True,
    )
    bag = bags.write_ros1(tmp_path / "drive.bag", drive)
    page.set_input_files("#import-file", str(bag))
    page.check("#import-unwarped")
    page.fill("#import-name", "uploaded drive")
    page.click("#import-submit")
    page.locator("#import-result").filter(has_text="frames").wait_for(timeout=20_000)
    route_id = int(page.locator("#import-result").text_content().split(":")[0].split()[-1])
    assert console.runtime.get_route(route_id).frames == len(drive.images)
    page.locator(f"tr[data-route-id='{route_id}'] .route-name").filter(
        has_text="uploaded drive"
    ).wait_for(timeout=5_000)
    page.fill("#import-odom-topic", "/nope")
    page.click("#import-submit")
    page.locator("#import-result.error").filter(has_text="/odom").wait_for(timeout=10_000)
