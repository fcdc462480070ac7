"""Teleop from the page in real headless Chromium: every way of letting go sends a stop at
once, teleop keeps its rate while the software-rendered 3-D view and a CPU load compete with
it, and a second page watches (and may take over) instead of being closed.

The stop is measured where it matters: when the robot driver was told to stop
(`CommandLog` wraps the simulated robot's driver), not on the 5 Hz status.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from tests.web.conftest import GAMEPAD_INIT, CommandLog, LiveConsole, cpu_load, open_page

pytestmark = [pytest.mark.browser, pytest.mark.serial]

#: A stop sent "at once" reaches the robot driver well within this (the server's own
#: dead-man is 0.5 s: anything near that means the page did not send the stop).
IMMEDIATE_S = 0.25


def _heading(console: LiveConsole) -> float:
    return console.runtime.sim_truth().theta_rad


def _turned(a: float, b: float) -> float:
    return abs(math.atan2(math.sin(b - a), math.cos(b - a)))


@pytest.fixture
def log(console: LiveConsole) -> Iterator[CommandLog]:
    with CommandLog(console.runtime.hardware.robot) as commands:
        yield commands
    # the next test starts with teleop free and the robot at rest
    deadline = time.monotonic() + 3.0
    while console.runtime.status().teleop_holder is not None and time.monotonic() < deadline:
        time.sleep(0.05)


def _stick_center(page: Any) -> tuple[float, float, float]:
    box = page.locator("#stick").bounding_box()
    return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2, box["width"] / 2


def _press_key(page: Any) -> None:
    page.locator("body").click(position={"x": 5, "y": 300})
    page.keyboard.down("a")  # turn on the spot: stays clear of obstacles


def _grab_stick(page: Any) -> None:
    x, y, r = _stick_center(page)
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x - 0.8 * r, y, steps=3)  # stick left: turn left on the spot


def _leave_stick(page: Any) -> None:
    x, y, r = _stick_center(page)
    page.mouse.move(x - 2.0 * r, y, steps=2)


HIDE_PAGE = """() => {
  Object.defineProperty(document, "hidden", {value: true, configurable: true});
  Object.defineProperty(document, "visibilityState", {value: "hidden", configurable: true});
  document.dispatchEvent(new Event("visibilitychange"));
}"""

CASES: dict[str, tuple[Callable[[Any], None], Callable[[Any], None]]] = {
    "key released": (_press_key, lambda p: p.keyboard.up("a")),
    "stick released": (_grab_stick, lambda p: p.mouse.up()),
    "stick left": (_grab_stick, _leave_stick),
    "stick pointercancel": (
        _grab_stick,
        lambda p: p.locator("#stick").dispatch_event("pointercancel"),
    ),
    "window blur": (_press_key, lambda p: p.evaluate("window.dispatchEvent(new Event('blur'))")),
    "page hidden": (_press_key, lambda p: p.evaluate(HIDE_PAGE)),
    "tab closed": (_press_key, lambda p: p.close()),
}


@pytest.mark.parametrize("case", list(CASES))
def test_letting_go_sends_a_stop_at_once(
    case: str, browser: Any, console: LiveConsole, log: CommandLog
) -> None:
    press, release = CASES[case]
    context, page = open_page(browser, console)
    try:
        page.locator("#speed-limit").evaluate(
            "(el) => { el.value = '0.3'; el.dispatchEvent(new Event('input')); }"
        )
        before = _heading(console)
        t_press = time.monotonic()
        press(page)
        time.sleep(1.0)
        assert _turned(before, _heading(console)) > math.radians(10), "the robot did not turn"
        assert len(log.moving_between(t_press, time.monotonic())) >= 12, "teleop rate < 12 Hz"
        t_release = time.monotonic()
        release(page)
        stop = log.first_stop_after(t_release)
        deadline = time.monotonic() + 1.0
        while stop is None and time.monotonic() < deadline:
            time.sleep(0.01)
            stop = log.first_stop_after(t_release)
        assert stop is not None, f"{case}: no stop reached the robot"
        # from the page's handling of the event (its own clock: the test harness's latency in
        # delivering the event is left out) to the robot driver
        released_ms = None if page.is_closed() else page.evaluate("window.retrace.releasedAtMs")
        delay = stop.t - t_release if released_ms is None else stop.wall - released_ms / 1000
        assert delay < IMMEDIATE_S, f"{case}: the stop reached the robot {delay:.3f} s after"
        # and nothing drives it again afterwards
        time.sleep(0.6)
        after = log.moving_between(stop.t, time.monotonic())
        assert not after, f"{case}: motion commanded after the stop: {after[:3]}"
        print(f"dead-man {case}: stop at the robot {delay * 1000:.0f} ms after letting go")
    finally:
        context.close()


@pytest.mark.slow
def test_teleop_keeps_its_rate_with_the_3d_view_on_and_both_cores_busy(
    browser: Any, console: LiveConsole, log: CommandLog
) -> None:
    context, page = open_page(browser, console, view=True)
    try:
        frame = page.frame_locator("#viser")
        frame.locator("canvas").first.wait_for(timeout=60_000)
        frame.get_by_text("current panorama").wait_for(timeout=60_000)
        with cpu_load(processes=2, max_s=30.0):
            time.sleep(2.0)  # the load and the view's rendering settle in
            before = _heading(console)
            page.locator("#controls").focus()
            t0 = time.monotonic()
            page.keyboard.down("a")
            time.sleep(3.0)
            t1 = time.monotonic()
            turned = _turned(before, _heading(console))
            page.keyboard.up("a")
            moving = log.moving_between(t0, t1)
            stats = page.evaluate(
                "({gap: window.retrace.maxGapMs, step: (window.retrace.view || {}).step,"
                " lag: (window.retrace.view || {}).worstLagMs, frozen: window.retrace.frozenStops})"
            )
        rate = len(moving) / (t1 - t0)
        gaps = [b.t - a.t for a, b in itertools.pairwise(moving)]
        w = abs(moving[len(moving) // 2].w) if moving else 0.0
        print(
            f"under load: {rate:.1f} commands/s at the robot, longest gap "
            f"{max(gaps, default=math.inf) * 1000:.0f} ms, turned {math.degrees(turned):.0f} deg "
            f"of {math.degrees(w * (t1 - t0)):.0f} commanded; page {stats}"
        )
        assert rate >= 15.0, f"teleop reached the robot at {rate:.1f} Hz under load"
        # the page's sender never paused as long as the server's dead-man; gaps at the robot
        # also include the loaded server's own scheduling, so they are only reported
        deadman_ms = console.runtime.teleop.limits.deadman_s * 1000
        assert stats["gap"] < deadman_ms, f"the page paused {stats['gap']:.0f} ms"
        # the robot really turned (before the page's fix it moved 0-7 % of the commanded
        # motion): at least 35 %, leaving room for the loaded server's own stalls, which can
        # trip its dead-man brake however steadily the page sends
        assert turned > 0.35 * w * (t1 - t0), f"turned only {math.degrees(turned):.1f} deg"
    finally:
        context.close()


def _drive_briefly(page: Any, seconds: float = 0.5) -> None:
    page.locator("body").click(position={"x": 5, "y": 300})
    page.keyboard.down("a")
    time.sleep(seconds)
    page.keyboard.up("a")


def test_a_second_page_watches_takes_over_after_confirming_and_the_first_is_told(
    browser: Any, console: LiveConsole, log: CommandLog
) -> None:
    ctx_a, a = open_page(browser, console)
    ctx_b, b = open_page(browser, console)
    try:
        a.locator("body").click(position={"x": 5, "y": 300})
        a.keyboard.down("a")  # A drives and holds teleop
        a.locator("#teleop-state[data-holder='me']").wait_for(timeout=3_000)
        # B is not closed: it stays connected, sees who drives, and is offered a takeover
        b.locator("#teleop-state").filter(has_text="held by").wait_for(timeout=3_000)
        # the header: "you" on the page that drives, the holder's id on the other
        a.locator("#status-holder").filter(has_text="you").wait_for(timeout=5_000)
        b.locator("#status-holder").filter(has_text="operator-").wait_for(timeout=5_000)
        assert b.locator("#teleop-state").get_attribute("data-ready") == "1"
        takeover = b.locator("#teleop-takeover")
        assert takeover.is_visible()
        dialogs: list[str] = []
        b.once("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
        takeover.click()  # dismissed: nothing changes
        time.sleep(0.5)
        assert dialogs and "Take over" in dialogs[0]
        assert a.locator("#teleop-state").get_attribute("data-holder") == "me"
        b.once("dialog", lambda d: d.accept())
        takeover.click()
        b.locator("#teleop-state[data-holder='me']").wait_for(timeout=3_000)
        a.locator("#teleop-state").filter(has_text="taken over by").wait_for(timeout=3_000)
        assert "bad" in (a.locator("#teleop-state").get_attribute("class") or "")
        assert b.locator("#teleop-takeover").is_hidden()
        t_taken = time.monotonic()
        time.sleep(0.8)  # A still holds its key down: it must no longer drive
        assert not log.moving_between(t_taken + 0.2, time.monotonic())
        a.keyboard.up("a")

        _drive_briefly(b)  # B drives, then goes quiet
        b.locator("#teleop-state[data-holder='me']").wait_for(timeout=3_000)
        time.sleep(2.3)  # > holder_idle_s: B loses the role, and is told
        b.locator("#teleop-state").filter(has_text="let go: no command for 2 s").wait_for(
            timeout=3_000
        )  # a note, not a fault: nobody took it
        assert "bad" not in (b.locator("#teleop-state").get_attribute("class") or "")
        t_a = time.monotonic()
        _drive_briefly(a, 0.8)  # now A may drive again without a takeover
        assert len(log.moving_between(t_a, time.monotonic())) >= 8
        a.locator("#teleop-state[data-holder='me']").wait_for(timeout=3_000)
    finally:
        ctx_a.close()
        ctx_b.close()


def test_a_gamepad_held_through_an_estop_does_not_drive_until_rearmed(
    browser: Any, console: LiveConsole, log: CommandLog
) -> None:
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    context.add_init_script(GAMEPAD_INIT)
    page = context.new_page()
    try:
        page.goto(console.url + "?view=0")
        page.locator("#teleop-state[data-ready='1']").wait_for(timeout=15_000)
        page.evaluate("window.__pad.axes[0] = -1.0; window.__pad.buttons[4].pressed = true")
        time.sleep(0.8)
        assert log.moving_between(time.monotonic() - 0.5, time.monotonic()), "pad did not drive"
        page.locator("body").click(position={"x": 5, "y": 300})
        page.keyboard.press("Escape")
        page.locator("#estop-banner").wait_for(timeout=3_000)
        page.click("#estop-release")
        page.locator("#estop-banner").wait_for(state="hidden", timeout=3_000)
        t_released = time.monotonic()
        time.sleep(0.8)  # LB and the stick still held: no motion until LB is let go
        assert not log.moving_between(t_released, time.monotonic())
        assert page.locator("#gamepad-state").text_content() == "release LB"
        page.evaluate("window.__pad.buttons[4].pressed = false")
        time.sleep(0.2)
        page.evaluate("window.__pad.buttons[4].pressed = true")
        t_rearmed = time.monotonic()
        time.sleep(0.8)
        assert len(log.moving_between(t_rearmed, time.monotonic())) >= 8
        page.evaluate("window.__pad.buttons[4].pressed = false")
    finally:
        context.close()
