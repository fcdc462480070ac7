"""What the page shows about the console's state, in real headless Chromium against the
simulator: the latched E-STOP, the server's speed limit, runs (start notice, refusal with a
hint, Space to stop, a finished run on a fresh page), the run history and the header's last
stop reason.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterator
from typing import Any

import pytest

from tests.web.conftest import (
    CommandLog,
    LiveConsole,
    open_page,
    put_at_start,
    sim_start_pose,
    teach_straight,
)

pytestmark = pytest.mark.browser

ROUTE_M = 3.0


@pytest.fixture(scope="module")
def route_id(console: LiveConsole) -> int:
    """A 3 m route without references (the first run picks them with defaults)."""
    return teach_straight(console, "state test route", ROUTE_M)


@pytest.fixture
def page(browser: Any, console: LiveConsole) -> Iterator[Any]:
    context, pg = open_page(browser, console)
    yield pg
    context.close()


def _wait_idle(console: LiveConsole, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while console.runtime.status().mode != "idle":
        assert time.monotonic() < deadline, "the console did not return to idle"
        time.sleep(0.1)


def _shows(text: str | None, value: float) -> None:
    """The page shows `value` to one decimal (JavaScript's `toFixed` rounds a half up where
    Python's format rounds it to even: 6.25 is "6.3" on the page, "6.2" in Python)."""
    assert text is not None and abs(float(text) - value) <= 0.05 + 1e-9, (text, value)


# ------------------------------------------------------------------ E-STOP
@pytest.mark.serial
def test_estop_latches_on_every_page_until_released(
    browser: Any, console: LiveConsole, page: Any
) -> None:
    other_ctx, other = open_page(browser, console)
    try:
        with CommandLog(console.runtime.hardware.robot) as log:
            assert page.locator("#estop-banner").is_hidden()
            assert page.locator("#estop-release").is_hidden()
            page.locator("body").click(position={"x": 5, "y": 300})
            page.keyboard.down("a")
            time.sleep(0.6)
            # a dead-man brake before the press (a page stalled by load) also reaches the
            # driver as `estop`: the E-STOP is the first one from the press on
            t_press = time.monotonic()
            page.keyboard.press("Escape")  # Esc = E-STOP, the key still held
            t_estop = time.monotonic()
            for pg in (page, other):  # the banner and the release button, on both pages
                pg.locator("#estop-banner").filter(has_text="E-STOP latched").wait_for(
                    timeout=3_000
                )
                pg.locator("#estop-release").wait_for(state="visible", timeout=3_000)
                assert pg.locator("#estop-release").is_visible()
            assert console.runtime.status().estop is True
            time.sleep(1.0)  # A is still held: nothing may drive the robot
            latched = [c.t for c in log.snapshot() if c.kind == "estop" and c.t >= t_press]
            assert latched, "the robot driver got no E-STOP"
            assert latched[0] - t_estop < 0.5
            assert not log.moving_between(latched[0], time.monotonic())
            page.keyboard.up("a")
            page.keyboard.down("a")  # pressed again while latched: still nothing
            time.sleep(0.6)
            page.keyboard.up("a")
            assert not log.moving_between(latched[0], time.monotonic())

            other.click("#estop-release")
            for pg in (page, other):
                pg.locator("#estop-banner").wait_for(state="hidden", timeout=3_000)
            assert console.runtime.status().estop is False
            page.locator("body").click(position={"x": 5, "y": 300})
            t_drive = time.monotonic()
            page.keyboard.down("a")  # after the release, a fresh press drives again
            time.sleep(0.8)
            page.keyboard.up("a")
            assert len(log.moving_between(t_drive, time.monotonic())) >= 8
    finally:
        other_ctx.close()


def test_the_estop_button_posts_an_estop(console: LiveConsole, page: Any) -> None:
    with CommandLog(console.runtime.hardware.robot) as log:
        t0 = time.monotonic()
        page.click("#estop")
        page.locator("#run-message").filter(has_text="E-STOP sent").wait_for(timeout=3_000)
        assert any(c.kind == "estop" and c.t >= t0 for c in log.snapshot())
    page.locator("#estop-banner").filter(has_text="E-STOP latched").wait_for(timeout=3_000)
    # the reason once, in words: not "e-stop: operator e-stop" under "E-STOP latched"
    assert console.runtime.status().estop_reason == "e-stop: pressed on the console"
    page.locator("#estop-reason").filter(has_text="pressed on the console").wait_for(timeout=3_000)
    assert page.inner_text("#estop-reason") == "pressed on the console"
    page.click("#estop-release")
    page.locator("#estop-banner").wait_for(state="hidden", timeout=3_000)


# ------------------------------------------------------------------ speed limit


def test_the_speed_slider_shows_the_servers_limit(console: LiveConsole, browser: Any) -> None:
    runtime = console.runtime
    runtime.set_speed_limit(0.75)
    context, page = open_page(browser, console)
    try:
        page.locator("#speed-limit-value").filter(has_text="0.75 m/s").wait_for(timeout=5_000)
        assert page.locator("#speed-limit").input_value() == "0.75"
        page.locator("#speed-limit").evaluate(  # the operator drags it to 0.30
            "(el) => { el.value = '0.3'; el.dispatchEvent(new Event('input'));"
            " el.dispatchEvent(new Event('change')); }"
        )
        deadline = time.monotonic() + 3.0
        while abs(runtime.status().speed_limit_mps - 0.3) > 1e-9:
            assert time.monotonic() < deadline, "the slider did not set the server's limit"
            time.sleep(0.05)
        runtime.set_speed_limit(0.55)  # changed elsewhere (another page, the API)
        page.locator("#speed-limit-value").filter(has_text="0.55 m/s").wait_for(timeout=5_000)
    finally:
        context.close()
        runtime.set_speed_limit(0.4)


# ------------------------------------------------------------------ runs


def _start_run_from_page(page: Any, route_id: int) -> None:
    page.locator(f"tr[data-route-id='{route_id}'] .route-run").click()


def test_a_run_shows_its_notice_completes_and_a_fresh_page_shows_it_finished(
    browser: Any, console: LiveConsole, page: Any, route_id: int
) -> None:
    runtime = console.runtime
    _wait_idle(console)
    put_at_start(console)
    page.locator(f"tr[data-route-id='{route_id}']").wait_for(timeout=5_000)
    with page.expect_response(
        lambda r: r.url.endswith("/api/runs") and r.request.method == "POST", timeout=20_000
    ) as answer:
        _start_run_from_page(page, route_id)
    started = answer.value.json()
    page.locator("#run-message").filter(has_text="started").wait_for(timeout=5_000)
    run_id = started["run_id"]
    assert runtime.status().active_run_id == run_id
    # the route had no references: the console picked them with defaults and says so
    assert started["references_selected"] is True and started["notice"], started
    assert started["notice"] in page.locator("#run-message").text_content()
    info = runtime.wait_run(run_id, timeout_s=60)
    assert info.state == "completed", info
    page.locator("#run-state").filter(has_text="completed").wait_for(timeout=5_000)
    # the message no longer says "started": it says the run ended
    page.locator("#run-message").filter(has_text=f"run {run_id} completed").wait_for(timeout=5_000)
    assert "error" not in (page.locator("#run-message").get_attribute("class") or "")

    context, fresh = open_page(browser, console)
    try:
        fresh.locator("#run-state").filter(has_text="completed").wait_for(timeout=5_000)
        time.sleep(1.0)  # telemetry keeps arriving: it must not turn it back to "running"
        assert "running" not in fresh.locator("#run-state").text_content()
        assert fresh.locator("#run-progress-text").text_content() == "100 %"
        row = fresh.locator(f"#runs-table tr[data-run-id='{run_id}']")
        row.wait_for(timeout=5_000)
        metrics = runtime.get_run(run_id).metrics
        route = metrics["lateral_all_cm"]  # over every step, beside the waypoint figures
        cell = row.locator(".run-lateral-route")
        _shows(cell.text_content(), route["max"])
        title = cell.get_attribute("title") or ""
        shown = re.search(r"avg ([0-9.]+), p95 ([0-9.]+) cm", title)
        assert shown is not None, title
        _shows(shown[1], route["avg"])
        _shows(shown[2], route["p95"])
        _shows(row.locator(".run-end").text_content(), metrics["end_error_cm"])
        _keep_and_drop_as_experience(fresh, runtime, route_id, run_id)
    finally:
        context.close()


def _keep_and_drop_as_experience(page: Any, runtime: Any, route_id: int, run_id: int) -> None:
    """The Trajectory panel of a completed run keeps it as an experience of its route, says
    so (also after picking the run again), and drops it after confirming."""
    page.locator(f"#runs-table tr[data-run-id='{run_id}']").click()
    keep = page.locator("#experience-keep")
    keep.wait_for(state="visible", timeout=5_000)
    assert page.locator("#experience-drop").is_hidden()
    posts: list[str] = []
    page.on("request", lambda r: posts.append(r.url) if r.method == "POST" else None)
    keep.dblclick()  # one keep: the buttons are disabled before anything is awaited
    message = page.locator("#experience-message")
    message.filter(has_text="kept as experience #").wait_for(timeout=30_000)
    kept_posts = [u for u in posts if u.endswith("/experiences")]
    assert len(kept_posts) == 1, posts
    assert kept_posts[0].endswith(f"/api/routes/{route_id}/experiences"), posts
    kept = [e for e in runtime.list_experiences(route_id) if e.run_id == run_id]
    assert len(kept) == 1, runtime.list_experiences(route_id)
    assert f"#{kept[0].id} of route {route_id}: {kept[0].count} places" in message.text_content()
    assert "error" not in (message.get_attribute("class") or "") and keep.is_hidden()
    assert runtime.get_run(run_id).kept_as == kept[0].id
    page.locator(f"#runs-table tr[data-run-id='{run_id}']").click()  # picked again: still kept
    page.locator("#experience-drop").wait_for(state="visible", timeout=5_000)
    message.filter(has_text=f"kept as experience #{kept[0].id}").wait_for(timeout=5_000)
    page.once("dialog", lambda dialog: dialog.accept())
    page.locator("#experience-drop").click()
    message.filter(has_text="dropped").wait_for(timeout=10_000)
    assert not [e for e in runtime.list_experiences(route_id) if e.run_id == run_id]
    keep.wait_for(state="visible", timeout=5_000)  # it can be kept again


def test_space_stops_a_run_without_a_stale_refusal_and_the_header_shows_why(
    console: LiveConsole, page: Any, route_id: int
) -> None:
    runtime = console.runtime
    _wait_idle(console)
    put_at_start(console)
    page.locator(f"tr[data-route-id='{route_id}']").wait_for(timeout=5_000)
    _start_run_from_page(page, route_id)
    page.locator("#status-mode").filter(has_text="repeating").wait_for(timeout=20_000)
    run_id = runtime.status().active_run_id
    time.sleep(1.0)
    page.locator("body").click(position={"x": 5, "y": 300})
    page.keyboard.press(" ")
    page.locator("#run-state").filter(has_text="stopped").wait_for(timeout=5_000)
    info = runtime.get_run(run_id)
    assert info.state == "stopped"
    time.sleep(0.5)
    assert "refused" not in page.locator("#teleop-state").text_content()
    reason = runtime.status().last_stop_reason
    assert reason, "the server recorded no stop reason"
    page.locator("#status-stop").filter(has_text=reason[:20]).wait_for(timeout=5_000)
    row = page.locator(f"#runs-table tr[data-run-id='{run_id}']")
    row.wait_for(timeout=5_000)
    assert row.locator(".run-end").text_content() == "–"  # end error: completed runs only
    # a new run clears the stale reason from the header
    _wait_idle(console)
    put_at_start(console)
    _start_run_from_page(page, route_id)
    page.locator("#status-mode").filter(has_text="repeating").wait_for(timeout=20_000)
    page.locator("#status-stop").filter(has_text="none").wait_for(timeout=5_000)
    second = runtime.status().active_run_id
    page.click("#run-stop")  # the button: the message then says the run stopped, and why
    message = page.locator("#run-message").filter(has_text=f"run {second} stopped at")
    message.wait_for(timeout=5_000)
    assert "stopped by operator" in message.text_content()
    assert "error" not in (page.locator("#run-message").get_attribute("class") or "")
    assert runtime.get_run(second).state == "stopped"
    _wait_idle(console)


def test_a_run_away_from_the_start_is_refused_with_a_hint_and_the_sim_can_fix_it(
    console: LiveConsole, page: Any, route_id: int
) -> None:
    runtime = console.runtime
    _wait_idle(console)
    x, y, _ = sim_start_pose(console)
    # well away from the route: on the campus's far avenue, facing north (metres beside the
    # path are refused too, by `core.lateral_check`: tests/server/services/test_closed_loop)
    runtime.sim_reset(200.0, 50.0, 90.0, None)
    time.sleep(0.3)
    page.locator(f"tr[data-route-id='{route_id}']").wait_for(timeout=5_000)
    _start_run_from_page(page, route_id)
    page.locator("#run-message").filter(has_text="refused").wait_for(timeout=20_000)
    assert page.locator("#run-hint").text_content().strip(), "no hint shown with the refusal"
    assert runtime.status().mode == "idle"
    button = page.locator("#sim-to-start")
    assert button.is_visible() and str(route_id) in button.text_content()
    button.click()
    page.locator("#run-message").filter(has_text="placed at the start").wait_for(timeout=5_000)
    truth = runtime.sim_truth()
    assert math.hypot(truth.x_m - x, truth.y_m - y) < 0.3
    _start_run_from_page(page, route_id)
    try:
        page.locator("#run-message").filter(has_text="started").wait_for(timeout=20_000)
    except Exception as error:  # say what the page said instead of only "timeout"
        said = page.locator("#run-message").text_content()
        raise AssertionError(f"the run at the start did not start: {said!r}") from error
    # the page localised the robot first and says where it was found
    assert "found at 0." in page.locator("#run-message").text_content()
    run_id = runtime.status().active_run_id
    runtime.stop_run(run_id)
    _wait_idle(console)


def test_a_reverse_run_from_the_page_turns_round_and_drives_back(
    console: LiveConsole, page: Any, route_id: int
) -> None:
    """Issue 16: at the route's end facing the way it was taught, "reverse" in the Run
    panel starts a run that turns on the spot (the page says so) and ends at the start."""
    runtime = console.runtime
    _wait_idle(console)
    x, y, th = sim_start_pose(console)
    heading = math.radians(th)
    end = (x + ROUTE_M * math.cos(heading), y + ROUTE_M * math.sin(heading))
    runtime.sim_reset(end[0], end[1], th, None)
    time.sleep(0.3)
    page.locator(f"tr[data-route-id='{route_id}']").wait_for(timeout=5_000)
    page.select_option("#run-direction", "reverse")
    _start_run_from_page(page, route_id)
    message = page.locator("#run-message").filter(has_text="started")
    message.wait_for(timeout=20_000)
    said = message.text_content()
    assert "reverse" in said and re.search(r"turning 1[6-9]\d° on the spot first", said), said
    page.locator("#run-state").filter(has_text="completed").wait_for(timeout=60_000)
    assert "reverse" in page.locator("#run-state").text_content()
    truth = runtime.sim_truth()
    assert math.hypot(truth.x_m - x, truth.y_m - y) < 0.5  # back where teaching began
    page.select_option("#run-direction", "forward")
    _wait_idle(console)


def test_headings_are_shown_wrapped_to_plus_minus_180(page: Any) -> None:
    wrapped = page.evaluate(
        "import('./util.js').then((m) => [540, 181, -190, 359.5, -180, 12].map(m.wrapDeg))"
    )
    assert wrapped == [180, -179, 170, -0.5, 180, 12]
    pose = page.locator("#robot-pose")
    pose.filter(has_text="°").wait_for(timeout=5_000)
    # named for what it is: the wheel odometry, not the map's frame
    label = page.locator("span:has(> #robot-pose)")
    assert label.text_content().startswith("odometry")
    assert "not the map's frame" in (label.get_attribute("title") or "")
    heading = float(re.findall(r"(-?[\d.]+)°", pose.text_content())[0])
    assert -180.0 <= heading <= 180.0


def test_history_shows_the_worst_lateral_error_beside_the_waypoint_figures(
    browser: Any, console: LiveConsole
) -> None:
    """The issue's case: waypoints 0.1 / 0.1 cm, worst anywhere 21.6 cm; the end error only
    for the completed run (served to the page as-is)."""
    import json

    def run(run_id: int, state: str, end_cm: float) -> dict[str, Any]:
        return {
            "id": run_id, "run_id": run_id, "route_id": 7, "method": "zk", "state": state,
            "progress": 1.0 if state == "completed" else 0.4,
            "stop_reason": None if state == "completed" else "operator stop",
            "stop_code": None, "frames": 100, "condition": None,
            "started_unix_s": 1_797_000_000.0 + run_id,
            "metrics": {
                "lateral_cm": {"max": 0.1, "avg": 0.1, "std": 0.0},
                "along_cm": {"max": 2.0, "avg": 1.0, "std": 0.5},
                "lateral_route_cm": {"max": 21.6, "avg": 3.2},
                "end_error_cm": end_cm, "loop_hz": 10.0,
            },
        }  # fmt: skip

    runs = [run(902, "stopped", 130.0) | {"direction": "reverse"}, run(901, "completed", 4.4)]
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    context.route(
        "**/api/runs",
        lambda r: r.fulfill(content_type="application/json", body=json.dumps(runs)),
    )
    page = context.new_page()
    try:
        page.goto(console.url + "?view=0")
        done = page.locator("#runs-table tr[data-run-id='901']")
        done.wait_for(timeout=10_000)
        assert done.locator(".run-lateral").text_content() == "0.1 / 0.1"
        assert done.locator(".run-lateral-route").text_content() == "21.6"
        assert done.locator(".run-end").text_content() == "4.4"
        stopped = page.locator("#runs-table tr[data-run-id='902']")
        assert stopped.locator(".run-lateral-route").text_content() == "21.6"
        assert stopped.locator(".run-end").text_content() == "–"
        assert "operator stop" in stopped.locator(".run-state").text_content()
        # which way each run drove (a record without `direction` drove forward)
        assert stopped.locator(".run-method").text_content() == "zk rev"
        assert done.locator(".run-method").text_content() == "zk"
    finally:
        context.close()
