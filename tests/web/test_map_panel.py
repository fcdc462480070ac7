"""The Map panel in real headless Chromium against the console on the simulator: the
network drawn, "Name a place here" (the robot localised on every route), delete, and a
route's deletion saying which places went with it."""

from __future__ import annotations

from typing import Any

import pytest

from tests.web.conftest import LiveConsole, open_page, teach_straight

pytestmark = pytest.mark.browser


def test_the_map_draws_the_route_names_a_place_here_and_deletes_it(
    browser: Any, console: LiveConsole
) -> None:
    route_id = teach_straight(console, "map lane", 6.0)
    console.runtime.select_references(route_id, 0.35, 5.0)
    assert console.runtime.network.wait_scans(60.0)
    context, page = open_page(browser, console)
    try:
        page.on("dialog", lambda dialog: dialog.accept())
        route = page.locator(f"#map-svg path.map-route[data-route-id='{route_id}']")
        route.wait_for(timeout=10_000)
        assert page.locator("#map-svg circle.map-place").count() == 2  # its start and end
        assert "No places yet" in page.inner_text("#places-table")

        page.fill("#place-name", "kerb")
        page.click("#place-here")
        row = page.locator("#places-table tr[data-place-id]")
        row.wait_for(timeout=20_000)
        assert row.locator("td.place-name").inner_text() == "kerb"
        assert f"route {route_id} at" in page.inner_text("#map-message")
        assert page.locator("#map-svg circle.map-named").count() == 1
        assert [p.name for p in console.runtime.network.places()] == ["kerb"]

        row.locator("button.place-delete").click()
        page.locator("#places-table tr.empty").wait_for(timeout=10_000)
        assert console.runtime.network.places() == []
        assert page.locator("#map-svg circle.map-named").count() == 0

        # deleting the route takes its places with it, and the page says which
        console.runtime.network.add_place("post", route_id, 2.0)
        page.locator(f"#routes-table tr[data-route-id='{route_id}'] button.route-delete").click()
        page.wait_for_function(
            "document.getElementById('routes-message').textContent.includes('post')"
        )
        assert console.runtime.network.places() == []
        page.locator("#map-svg path.map-route").wait_for(state="detached", timeout=10_000)
    finally:
        context.close()


def test_go_sends_the_robot_to_a_place_as_a_mission(browser: Any, console: LiveConsole) -> None:
    """Issue 16: "Go" on a place (confirmed) starts a mission from where the robot is; the
    panel follows it to its end at the place."""
    from tests.web.conftest import put_at_start

    route_id = teach_straight(console, "go lane", 5.0)
    console.runtime.select_references(route_id, 0.35, 5.0)
    assert console.runtime.network.wait_scans(60.0)
    place = console.runtime.network.add_place("bench", route_id, 3.0)
    put_at_start(console)
    context, page = open_page(browser, console)
    try:
        page.on("dialog", lambda dialog: dialog.accept())
        row = page.locator(f"#places-table tr[data-place-id='{place.id}']")
        row.wait_for(timeout=10_000)
        row.locator("button.place-go").click()
        page.locator("#mission-state[data-state='running']").wait_for(timeout=20_000)
        assert not page.locator("#mission-stop").is_disabled()
        page.locator("#mission-state[data-state='completed']").wait_for(timeout=90_000)
        said = page.inner_text("#mission-state")
        assert "cm from the goal" in said and "→ route" in said, said
        missions = console.runtime.missions.list()
        assert missions[-1].state == "completed"
        assert missions[-1].metrics["goal_error_m"] <= 0.5
        assert page.locator("#mission-stop").is_disabled()
    finally:
        context.close()
        console.runtime.delete_route(route_id)
