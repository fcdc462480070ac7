"""The page's layout in real headless Chromium, on a phone (390 x 844) and a desktop
(1400 x 900), with a taught route, a finished run and long names; with RETRACE_SCREENSHOTS=1
it also saves the README's screenshots `docs/img/console-desktop.png` and
`docs/img/console-phone.png`.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import pytest

from server.services.errors import InvalidRequest
from tests.web.conftest import (
    DESKTOP,
    PHONE,
    LiveConsole,
    open_page,
    put_at_start,
    teach_straight,
)

#: serial: a software-rendered page beside a busy second core outlasted playwright's timeouts.
pytestmark = [pytest.mark.browser, pytest.mark.serial]

DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"
LONG_NAME = "north campus loop via the library, the long footpath and the car park " * 2
HIDE_VIEWER_TOAST = """() => { const d = document.getElementById('viser').contentDocument;
  if (!d) return; const s = d.createElement('style');
  s.textContent = '.mantine-Notifications-root { display: none !important; }';
  d.head.appendChild(s); }"""


@pytest.fixture(scope="module")
def populated(console: LiveConsole) -> LiveConsole:
    """A route with a long name, one completed run and a long last stop reason."""
    runtime = console.runtime
    route_id = teach_straight(console, LONG_NAME[:80], 2.0)
    put_at_start(console)
    run_id = runtime.start_run(route_id, "zk").run_id
    assert runtime.wait_run(run_id, timeout_s=60).state == "completed"
    runtime.estop("operator pressed the E-STOP because a delivery van parked across the path")
    runtime.release_estop()
    return console


def _save(png: bytes, name: str, width: int) -> None:
    """Refresh the README screenshot only when asked (RETRACE_SCREENSHOTS=1): a test run
    must not rewrite tracked files."""
    if os.environ.get("RETRACE_SCREENSHOTS") != "1":
        return
    from tests.web.test_screenshots import _save_small

    _save_small(png, DOCS_IMG / name, width)


def _boxes(page: Any, selector: str) -> list[dict[str, Any]]:
    return page.evaluate(
        """(sel) => Array.from(document.querySelectorAll(sel))
             .filter((e) => e.offsetParent !== null)
             .map((e) => { const r = e.getBoundingClientRect();
               return {id: e.id || e.className || e.textContent.trim().slice(0, 20),
                       left: r.left, right: r.right, top: r.top + scrollY,
                       bottom: r.bottom + scrollY}; })""",
        selector,
    )


def test_phone_has_no_horizontal_overflow_and_every_panel_and_button_fits(
    browser: Any, populated: LiveConsole
) -> None:
    context, page = open_page(browser, populated, view=True, viewport=PHONE)
    try:
        page.locator("#runs-table tbody tr").first.wait_for(timeout=10_000)
        page.locator("#routes-table tbody tr").first.wait_for(timeout=10_000)
        page.frame_locator("#viser").get_by_text("current panorama").wait_for(timeout=60_000)
        width = page.evaluate("innerWidth")
        assert width == PHONE["width"]
        scroll_width = page.evaluate("document.documentElement.scrollWidth")
        assert scroll_width <= width, f"the page is {scroll_width} px wide on a {width} px phone"
        for box in _boxes(page, ".panel, #view"):
            assert box["left"] >= 0 and box["right"] <= width + 0.5, f"panel cut off: {box}"
        buttons = _boxes(page, "button")
        assert len(buttons) >= 8
        for box in buttons:
            assert box["left"] >= 0 and box["right"] <= width + 0.5, f"button cut off: {box}"
        # finger-sized controls for a run and a mission; Stop mission beside the mission's
        # state, above the lists (not under them, where a new operator would not look)
        for sel in ("#run-stop", "#run-direction", "#run-method", "#mission-stop"):
            box = page.locator(sel).bounding_box()
            assert box is not None and box["height"] >= 40, (sel, box)
        stop, places = page.locator("#mission-stop"), page.locator("#places-table")
        assert stop.bounding_box()["y"] < places.bounding_box()["y"]  # type: ignore[index]
        # every panel can be scrolled to (the sticky header does not hide the page's end)
        page.locator("#history-panel").scroll_into_view_if_needed()
        assert page.locator("#history-panel").is_visible()
        page.evaluate(HIDE_VIEWER_TOAST)
        page.locator("#viser").scroll_into_view_if_needed()
        time.sleep(3.0)  # the view renders at a capped frame rate without a GPU
        page.evaluate("window.scrollTo(0, 0)")
        _save(page.screenshot(full_page=True, timeout=60_000), "console-phone.png", 390)
        # a run picked: its Trajectory panel, with Keep as experience, fits as well
        page.locator("#runs-table tbody tr").first.click()
        page.locator("#experience-keep").wait_for(state="visible", timeout=10_000)
        assert page.evaluate("document.documentElement.scrollWidth") <= width
        for box in _boxes(page, "#trajectory-panel, #trajectory-panel button"):
            assert box["left"] >= 0 and box["right"] <= width + 0.5, f"cut off: {box}"
        keep = page.locator("#experience-keep").bounding_box()
        assert keep is not None and keep["height"] >= 40, keep  # finger-sized
    finally:
        context.close()


def test_desktop_shows_the_run_panel_without_scrolling_and_the_header_on_one_line(
    browser: Any, populated: LiveConsole
) -> None:
    context, page = open_page(browser, populated, view=True, viewport=DESKTOP)
    try:
        page.locator("#runs-table tbody tr").first.wait_for(timeout=10_000)
        page.locator("#status-stop").filter(has_text="delivery van").wait_for(timeout=10_000)
        run = page.locator("#run-panel").bounding_box()
        assert run is not None and run["y"] + run["height"] <= DESKTOP["height"], run
        # the history table fits its panel
        fits = page.evaluate(
            """() => { const t = document.getElementById('runs-table');
                 const p = document.getElementById('history-panel');
                 return [t.scrollWidth, p.clientWidth]; }"""
        )
        assert fits[0] <= fits[1], f"history table {fits[0]} px in a {fits[1]} px panel"
        # the long route name is shown whole (it wraps in its cell), the table fits its panel
        name = page.evaluate(
            """() => { const c = document.querySelector('#routes-table td.route-name');
                 const p = document.getElementById('routes-panel');
                 return [c.textContent, c.scrollWidth, c.clientWidth,
                         document.getElementById('routes-table').scrollWidth, p.clientWidth]; }"""
        )
        assert name[0] == LONG_NAME[:80] and name[1] <= name[2], name
        assert name[3] <= name[4], f"routes table {name[3]} px in a {name[4]} px panel"
        # the header stays on one line; the long stop reason is cut with an ellipsis
        header = _boxes(page, "#status-bar > *")
        tops = {round(b["top"] + (b["bottom"] - b["top"]) / 2) for b in header}
        assert max(tops) - min(tops) <= 4, f"the header wraps: {header}"
        stop = page.evaluate(
            """() => { const s = document.getElementById('status-stop').parentElement;
                 return [s.scrollWidth, s.clientWidth, getComputedStyle(s).textOverflow]; }"""
        )
        assert stop[0] > stop[1] and stop[2] == "ellipsis", stop
        # ... while the short values are shown whole (they were cut to "robot lin…",
        # "battery 1…" beside a long stop reason), also while teaching
        runtime = populated.runtime
        route_id = runtime.teach_start("layout header check")
        try:
            page.locator("#status-mode").filter(has_text="teaching").wait_for(timeout=5_000)
            cut = page.evaluate(
                """() => [...document.querySelectorAll('#status-bar .stat:not(.long)')]
                     .filter((e) => e.scrollWidth > e.clientWidth)
                     .map((e) => e.textContent.trim())"""
            )
            assert cut == [], f"short header values cut off: {cut}"
            header = _boxes(page, "#status-bar > *")
            tops = {round(b["top"] + (b["bottom"] - b["top"]) / 2) for b in header}
            assert max(tops) - min(tops) <= 4, f"the header wraps while teaching: {header}"
        finally:  # nothing driven: not saved as a route; its empty record goes
            with pytest.raises(InvalidRequest):
                runtime.teach_stop()
            runtime.delete_route(route_id)
        # no button of the left column is cut off by its panel (or hidden under the view)
        panels = _boxes(page, "#controls .panel")
        right = max(p["right"] for p in panels)
        for box in _boxes(page, "#controls button"):
            assert box["right"] <= right + 0.5, f"button cut off: {box} (panels end at {right})"
        estop = page.locator("#estop").bounding_box()
        assert estop is not None and estop["x"] + estop["width"] <= DESKTOP["width"]
        frame = page.frame_locator("#viser")
        frame.get_by_text("current panorama").wait_for(timeout=60_000)
        frame.locator(".uplot").first.wait_for(timeout=60_000)
        page.evaluate(HIDE_VIEWER_TOAST)
        time.sleep(3.0)  # the view renders at a capped frame rate without a GPU
        _save(page.screenshot(timeout=60_000), "console-desktop.png", 1400)
    finally:
        context.close()
