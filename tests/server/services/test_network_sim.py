"""The network on the simulator, through the real stack: two routes taught on the campus,
the second starting on the first and sharing its path for 18 m; the junctions the scans
find, checked against the simulator's ground truth; places, the map and a plan."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from server.assembly import build_runtime
from server.config import Settings
from server.eval.scripted import drive_polyline
from server.hardware import hardware_from_sim
from server.services.errors import NotAtStart
from server.services.metrics import route_distances_m
from server.services.runtime import Runtime
from server.sim.conditions import TEACHING_CONDITION
from server.sim.hardware import SimHardware

pytestmark = pytest.mark.slow

#: Route A: the campus world's "short" route; route B starts 12 m along it and goes on
#: straight where A turns left at 30 m.
A_POINTS = [(0.0, 0.0), (30.0, 0.0), (30.0, 20.0)]
B_POINTS = [(12.0, 0.0), (46.0, 0.0)]


@dataclass
class Net:
    runtime: Runtime
    sim: SimHardware
    a: int
    b: int


def teach(rt: Runtime, sim: SimHardware, name: str, points: list[tuple[float, float]]) -> int:
    """Teach `points` by the scripted operator, its commands on the same simulated steps on
    every invocation (the junctions found do not depend on the machine's load)."""
    (x0, y0), (x1, y1) = points[0], points[1]
    rt.sim_reset(x0, y0, math.degrees(math.atan2(y1 - y0, x1 - x0)), TEACHING_CONDITION)
    with sim.scripted() as steps:
        steps.sleep(1.0)  # the camera sees the new place (and its gain settles)
        route_id = rt.teach_start(name)
        drive_polyline(rt, points, wait=steps.sleep)
    rt.teach_stop()
    rt.select_references(route_id, 0.35, 5.0)
    return route_id


def two_routes(
    folder: Path, first: list[tuple[float, float]], second: list[tuple[float, float]]
) -> Iterator[Net]:
    """A runtime on the simulator with `first` then `second` taught (references selected)
    and the junction scans done."""
    sim = SimHardware(condition=TEACHING_CONDITION, time_scale=50.0)
    settings = Settings(hardware="sim", routes_db=folder / "routes_db")
    rt = build_runtime(settings, hardware=hardware_from_sim(sim))
    rt.start()
    try:
        a = teach(rt, sim, "first", first)
        b = teach(rt, sim, "second", second)
        assert rt.junctions.wait_scans(300.0)
        yield Net(rt, sim, a, b)
    finally:
        rt.close()


@pytest.fixture(scope="module")
def net(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Net]:
    yield from two_routes(tmp_path_factory.mktemp("network"), A_POINTS, B_POINTS)


def truth_at(rt: Runtime, route_id: int, distance_m: float) -> np.ndarray:
    """The simulator's true (x, y, theta) where route `route_id` was taught at `distance_m`."""
    frames = rt.store.teach_frames(route_id, images=False)
    d = route_distances_m(frames.wheels)
    theta = np.unwrap(frames.truth[:, 2])
    return np.array(
        [np.interp(distance_m, d, frames.truth[:, k]) for k in (0, 1)]
        + [np.interp(distance_m, d, theta)]
    )


def test_the_scans_find_where_the_routes_meet_within_half_a_metre(net: Net) -> None:
    rt = net.runtime
    junctions = rt.junctions.in_force()
    print("\njunctions:", junctions)
    assert junctions, "no junction found between the two routes"
    assert all({j.route_a, j.route_b} == {net.a, net.b} for j in junctions)
    starts = []
    for j in junctions:
        pa, pb = truth_at(rt, j.route_a, j.distance_a_m), truth_at(rt, j.route_b, j.distance_b_m)
        assert math.hypot(*(pa[:2] - pb[:2])) < 0.5, j
        rel = math.degrees(pa[2] - pb[2])
        assert abs((j.relative_heading_deg - rel + 180) % 360 - 180) < 10.0, j
        b_m = j.distance_b_m if j.route_b == net.b else j.distance_a_m
        starts.append(b_m)
    assert min(starts) < 2.0  # B's start is on A: a junction there


def test_places_the_map_and_a_plan_over_the_junction(net: Net) -> None:
    rt = net.runtime
    rt.sim_reset(40.0, 0.0, 0.0, TEACHING_CONDITION)  # on B only, 28 m along it
    net.sim.clock.sleep(0.5)
    place, here = rt.network.add_place_here("east end")
    assert here.route_id == net.b and place.distance_m == pytest.approx(28.0, abs=0.5)
    rt.sim_reset(30.0, 15.0, 90.0, TEACHING_CONDITION)  # on A's last leg, facing along it
    net.sim.clock.sleep(0.5)
    planned = rt.network.plan(goal_place_id=place.id)
    legs = planned.plan.legs
    print("\nplan:", planned)
    assert planned.start[0] == net.a and planned.start[2] == "forward"
    assert [(g.route_id, g.direction) for g in legs] == [(net.a, "reverse"), (net.b, "forward")]
    assert legs[0].turn_deg == pytest.approx(180.0, abs=1e-6)  # it faces the other way
    assert legs[-1].to_m == pytest.approx(place.distance_m)
    network = rt.network.network()
    by_id = {n.id: n for n in network.nodes}
    end = by_id[f"place:{place.id}"]
    assert math.hypot(end.x_m - 40.0, end.y_m - 0.0) < 1.0  # A's odometry frame ~ the world's
    rt.sim_reset(100.0, -50.0, 180.0, TEACHING_CONDITION)  # on a path no route was taught on
    net.sim.clock.sleep(0.5)
    with pytest.raises(NotAtStart, match="no taught route") as refused:
        print(rt.network.locate())
    assert "Drive the robot onto a taught route" in refused.value.hint

