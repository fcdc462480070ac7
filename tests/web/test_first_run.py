"""A new operator's first minutes in real headless Chromium: the empty console fits a phone,
a route given references says where the robot is on it, and the localise message says
each fact once."""

from __future__ import annotations

import contextlib
from typing import Any

import pytest

from server.services.errors import InvalidRequest
from tests.web.conftest import DESKTOP, PHONE, LiveConsole, open_page, put_at_start, teach_straight

pytestmark = pytest.mark.browser

#: a localise answer beside the path (as `POST /api/routes/{id}/localise` gives it)
BESIDE = {
    "on_route": False, "beside_path": True, "distance_m": 9.07, "parallax_deg": -6.76,
    "heading_deg": -4.1, "direction": "forward", "peak": 0.55, "spread_m": 0.0,
    "can_start": False,
    "detail": "beside route 1: found at 9.1 m, but standing to the right of the taught path "
    "(seen against it, the view behind turns 6.8° from the view ahead; on the path at most "
    "4°, about 1 m off)",
}  # fmt: skip
#: a localise answer off the route
OFF = {
    "on_route": False, "beside_path": False, "distance_m": 17.7, "parallax_deg": 36.6,
    "heading_deg": -81.6, "direction": "reverse", "peak": 0.37, "spread_m": 0.0,
    "can_start": False,
    "detail": "not on route 1: the camera image matches no place on it clearly enough "
    "(best 0.37 at 17.7 m, 0.34 at 24.1 m)",
}  # fmt: skip


def test_the_empty_routes_table_wraps_its_hint_inside_the_panel(
    browser: Any, console: LiveConsole
) -> None:
    """With no route yet, the first-run hint wrapped onto one 830 px line and made the whole
    page 846 px wide on a 390 px phone (and ran out of the panel on a desktop)."""
    for viewport in (PHONE, DESKTOP):
        context, page = open_page(browser, console, viewport=viewport)
        try:
            page.locator("#routes-table tr.empty").wait_for(timeout=10_000)
            width = page.evaluate("document.documentElement.scrollWidth")
            assert width <= viewport["width"], f"the page is {width} px wide on {viewport}"
            table, panel = page.evaluate(
                """() => [document.getElementById('routes-table').scrollWidth,
                          document.getElementById('routes-panel').clientWidth]"""
            )
            assert table <= panel, f"routes table {table} px in a {panel} px panel ({viewport})"
            if viewport is PHONE:  # the Teach panel is screens further down: the hint goes there
                teach = page.locator("#teach-panel")
                assert not teach.is_visible() or not _in_view(page, "#teach-panel")
                page.locator("#routes-teach-link").click()
                page.wait_for_function(
                    "() => document.activeElement && document.activeElement.id === 'teach-name'",
                    timeout=5_000,
                )
                assert _in_view(page, "#teach-panel")
        finally:
            context.close()


def _in_view(page: Any, selector: str) -> bool:
    """The element's top edge lies inside the viewport, not under the sticky header."""
    return bool(page.evaluate(
        """(sel) => { const r = document.querySelector(sel).getBoundingClientRect();
             const header = document.getElementById('top').getBoundingClientRect().bottom;
             return r.top >= header - 1 && r.top < innerHeight; }""",
        selector,
    ))


def test_the_localise_message_says_each_fact_once(browser: Any, console: LiveConsole) -> None:
    context, page = open_page(browser, console)
    try:
        said = page.evaluate(
            "(rs) => import('./run.js').then((m) => rs.map(m.locateText))", [BESIDE, OFF]
        )
    finally:
        context.close()
    assert said[0] == "beside the route: at 9.1 m but to the right of the taught path"
    assert said[1] == OFF["detail"]


def test_selecting_references_says_where_the_robot_is_on_the_route(
    browser: Any, console: LiveConsole
) -> None:
    """With one route the select never changes, so only the selection itself can say it."""
    route_id = teach_straight(console, "first", 3.0)
    put_at_start(console)
    context, page = open_page(browser, console)
    try:
        page.locator(f"#references-route option[value='{route_id}']").wait_for(
            state="attached", timeout=10_000
        )
        assert "found at" not in page.locator("#run-message").text_content()
        page.click("#references-select")
        page.locator("#references-result").filter(has_text="references,").wait_for(timeout=60_000)
        message = page.locator("#run-message").filter(has_text="found at")
        message.wait_for(timeout=30_000)
        assert message.text_content().startswith("found at 0."), message.text_content()
    finally:
        context.close()


def test_the_header_shows_the_whole_mode_beside_a_long_holder_and_stop_reason(
    browser: Any, console: LiveConsole
) -> None:
    """While teaching on a desktop, the page's teleop holder and a long last stop reason cut
    the mode itself to "teachi…"; the mode is never cut (the long ones give way)."""
    runtime = console.runtime
    runtime.estop("operator pressed the E-STOP because a delivery van parked across the path")
    runtime.release_estop()
    runtime.teach_start("header")
    context, page = open_page(browser, console, viewport=DESKTOP)
    try:
        page.locator("#status-mode").filter(has_text="teaching").wait_for(timeout=10_000)
        page.locator("#drive-panel h2").click()  # the page, not a field, has the keys
        page.keyboard.down("w")
        page.locator("#status-holder").filter(has_text="you").wait_for(timeout=10_000)
        assert (page.get_attribute("#status-holder", "title") or "").startswith("operator")
        cut = page.evaluate(
            """() => { const s = document.getElementById('status-mode').parentElement;
                 return [s.scrollWidth, s.clientWidth]; }"""
        )
        page.keyboard.up("w")
        assert cut[0] <= cut[1], f"the mode is cut: {cut[0]} px of text in {cut[1]} px"
    finally:
        context.close()
        with contextlib.suppress(InvalidRequest):  # under 1 m: kept as an incomplete route
            runtime.teach_stop()
