"""The Map panel in real headless Chromium against the console on the simulator: the
network drawn, "Name a place here" (the robot localised on every route), delete, and a
route's deletion saying which places went with it."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest

from server.eval.scripted import drive_polyline
from tests.web.conftest import LiveConsole, open_page, put_at_start, sim_start_pose, teach_straight

pytestmark = pytest.mark.browser


def test_the_map_draws_the_route_names_a_place_here_and_deletes_it(
    browser: Any, console: LiveConsole
) -> None:
    route_id = teach_straight(console, "map lane", 6.0)
    console.runtime.select_references(route_id, 0.35, 5.0)
    assert console.runtime.junctions.wait_scans(60.0)
    context, page = open_page(browser, console)
    try:
        page.on("dialog", lambda dialog: dialog.accept())
        route = page.locator(f"#map-svg path.map-route[data-route-id='{route_id}']")
        route.wait_for(timeout=10_000)
        assert page.locator("#map-svg circle.map-place").count() == 2  # its start and end
        assert "No places yet" in page.inner_text("#places-table")

        # outside a run: picking the route localises the robot, and the map draws it there
        x, y, th = sim_start_pose(console)
        put_at_start(console)
        time.sleep(0.5)
        page.locator("#references-route").select_option(str(route_id))
        marker = page.locator("#map-robot[data-localised='1']:not(.stale)")
        marker.wait_for(timeout=20_000)
        assert abs(float(marker.get_attribute("data-distance-m") or "nan")) < 0.5  # the start
        _assert_on_the_drawn_route(page, route_id)
        # driven by hand 1.5 m on, it is no longer known to be there: "last seen"
        heading = math.radians(th)
        ahead = (x + 1.5 * math.cos(heading), y + 1.5 * math.sin(heading))
        drive_polyline(console.runtime, [(x, y), ahead])
        page.locator("#map-robot.stale[data-localised='1']").wait_for(timeout=6_000)
        time.sleep(0.6)  # the scripted teleop's hold on teleop lapses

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


def test_a_junction_the_map_left_out_is_listed_with_why_and_can_be_joined_anyway(
    browser: Any, console: LiveConsole
) -> None:
    """The scan's junctions the map check left out (`rejected_junctions` of `GET /api/map`)
    are listed in the junctions table with how far apart the map puts their ends; "Join
    anyway" (confirmed) adds it as the operator's (`force`), and it is listed as left out no
    more."""
    from server.store.network import JunctionRecord

    a = teach_straight(console, "join a", 5.0)
    b = teach_straight(console, "join b", 5.0)
    rt = console.runtime
    length_a = rt.network.data.complete_length(a)
    rt.junctions.add(a, length_a, b, 0.0, 0.0)  # b goes on where a ends
    # a scan's find: b at 4 m is a at 1 m, where the map puts b's 4 m at a's ~9 m
    found = JunctionRecord(0, b, 4.0, a, 1.0, 0.0, 0.5, "scan", 0.0)
    assert rt.junctions.held_by_map(b, [found]) == []
    (left_out,) = rt.junctions.rejected
    assert left_out.residual_m == pytest.approx(length_a + 3.0, abs=0.3)
    apart = f"{left_out.residual_m:.1f} m apart"
    context, page = open_page(browser, console)
    try:
        row = page.locator("#junctions-table tr.rejected")
        row.wait_for(timeout=10_000)
        why = row.locator("td.why").inner_text()
        assert "left out" in why and apart in why, why
        asked: list[str] = []
        page.on("dialog", lambda dialog: (asked.append(dialog.message), dialog.accept()))
        row.locator("button.junction-force").click()
        page.locator("#junctions-table tr.rejected").wait_for(state="detached", timeout=10_000)
        assert asked and apart in asked[0], asked
        assert "joined: junction" in page.inner_text("#map-message")
        added = [j for j in rt.junctions.in_force() if j.route_a == b and j.route_b == a]
        assert [(j.distance_a_m, j.distance_b_m, j.source) for j in added] == [
            (4.0, 1.0, "operator")
        ]
        assert rt.junctions.rejected == []
        assert page.locator("#junctions-table tr[data-junction-id]").count() == 2
    finally:
        context.close()
        rt.delete_route(a)
        rt.delete_route(b)


GEOMETRY = """async () => {
  const g = await import('./map_geometry.js');
  const route = {path: [[0, 0], [10, 0], [10, 5]], distances_m: [0, 10, 15]};
  return {mid: g.pointAt(route, 12.5), before: g.pointAt(route, -1),
          back: g.pathBetween(route, 12, 4), d: g.svgD([[1, 2], [3, 4]])};
}"""


def test_go_sends_the_robot_to_a_place_as_a_mission(browser: Any, console: LiveConsole) -> None:
    """Issue 16: "click a place to go there (with a confirm)": a tap on the place on the map
    previews the plan while the confirm is open, and declined nothing moves; "Go"
    (confirmed) starts a mission from where the robot is; the map shows the plan, its
    current leg and the robot moving along it; the panel follows it to its end."""
    from tests.web.conftest import put_at_start

    route_id = teach_straight(console, "go lane", 5.0)
    console.runtime.select_references(route_id, 0.35, 5.0)
    assert console.runtime.junctions.wait_scans(60.0)
    place = console.runtime.network.add_place("bench", route_id, 3.0)
    put_at_start(console)
    context, page = open_page(browser, console)
    try:
        assert page.evaluate(GEOMETRY) == {
            "mid": [10, 2.5], "before": [0, 0], "back": [[10, 2], [10, 0], [4, 0]],
            "d": "M1 -2 L3 -4",
        }  # fmt: skip
        # a tap on the place: what the map shows while the confirm is open, then declined
        page.evaluate(
            """() => { window.__confirm = window.confirm;
                 window.confirm = (text) => { window.__asked = {text,
                   preview: document.querySelectorAll('#map-svg path.map-preview').length};
                   return false; }; }"""
        )
        target = page.locator(f"#map-svg circle.map-hit[data-node-id='place:{place.id}']")
        target.wait_for(timeout=10_000)
        target.click()
        page.wait_for_function("window.__asked !== undefined", timeout=20_000)
        asked = page.evaluate("window.__asked")
        assert asked["preview"] == 1, asked
        assert "Send the robot to bench" in asked["text"] and "→ route" in asked["text"], asked
        page.locator("#map-message").filter(has_text="not sent").wait_for(timeout=5_000)
        assert page.locator("#map-svg path.map-leg").count() == 0
        shown = console.runtime.missions.current()
        assert shown is None or shown.state != "running"
        page.evaluate("() => { window.confirm = window.__confirm; }")

        page.on("dialog", lambda dialog: dialog.accept())
        row = page.locator(f"#places-table tr[data-place-id='{place.id}']")
        row.wait_for(timeout=10_000)
        row.locator("button.place-go").click()
        page.locator("#mission-state[data-state='running']").wait_for(timeout=20_000)
        assert not page.locator("#mission-stop").is_disabled()
        # the plan is on the map, its one leg the current one, ending at the place
        leg = page.locator("#map-svg path.map-leg-current[data-leg='0']")
        leg.wait_for(timeout=5_000)
        # the robot's marker moves along the route as the run reports its distance
        robot = page.locator("#map-robot:not(.stale)")
        robot.wait_for(timeout=20_000)
        first = float(robot.get_attribute("data-distance-m") or "nan")
        page.wait_for_function(
            "(d) => { const r = document.getElementById('map-robot');"
            " return r && Number(r.dataset.distanceM) > d + 0.5; }",
            arg=first,
            timeout=30_000,
        )
        _assert_on_the_drawn_route(page, route_id)
        page.locator("#mission-state[data-state='completed']").wait_for(timeout=90_000)
        said = page.inner_text("#mission-state")
        assert "cm from the goal" in said and "→ route" in said, said
        missions = console.runtime.missions.list()
        assert missions[-1].state == "completed"
        assert missions[-1].metrics["goal_error_m"] <= 0.5
        assert page.locator("#mission-stop").is_disabled()
        assert "arrived" in page.inner_text("#map-message")
        # ended: the plan goes; the marker stays where the robot was last seen
        page.locator("#map-svg path.map-leg").first.wait_for(state="detached", timeout=5_000)
        page.locator("#map-robot.stale").wait_for(timeout=5_000)
        assert abs(float(page.get_attribute("#map-robot", "data-distance-m") or "nan") - 3.0) < 0.6
    finally:
        context.close()
        active = console.runtime.missions.current()
        if active is not None and active.state == "running":  # a failed check mid-mission
            console.runtime.missions.stop(active.id)
            console.runtime.missions.wait(active.id, 30.0)
        console.runtime.delete_route(route_id)


def _assert_on_the_drawn_route(page: Any, route_id: int) -> None:
    """The marker stands where `GET /api/map`'s path puts its distance (known answer)."""
    import numpy as np

    route = page.evaluate(
        "async (id) => (await (await fetch('api/map')).json()).routes"
        ".find((r) => r.route_id === id)",
        route_id,
    )
    # one read of the marker: it moves between separate reads while the robot drives
    marker = page.evaluate(
        "() => { const r = document.getElementById('map-robot').dataset;"
        " return [r.distanceM, r.xM, r.yM].map(Number); }"
    )
    d, got = marker[0], marker[1:]
    path = np.asarray(route["path"])
    want = [float(np.interp(d, route["distances_m"], path[:, k])) for k in (0, 1)]
    assert np.allclose(got, want, atol=0.02), (got, want, d)
