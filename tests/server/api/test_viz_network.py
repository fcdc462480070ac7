"""The network in the live view: a real viser server, a scripted feed (issue 16: "the viser
scene draws every route of the network and the plan, and the current leg")."""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Iterator
from typing import Any

import numpy as np
import pytest

from core.network import Junction, Place, RouteShape, build_network
from server.services.missions import MissionInfo
from server.services.telemetry import Telemetry
from server.store.network import LegRecord
from server.viz import LiveView
from server.viz_network import NetworkLayer, SceneNetwork, scene_network
from tests.server.api.test_viz import _wait


def straight(route_id: int, length_m: float) -> RouteShape:
    d = np.linspace(0.0, length_m, int(length_m) + 1)
    return RouteShape(route_id, f"r{route_id}", d, np.stack([d, 0 * d, 0 * d], 1))


#: Route 1: 10 m east; route 2 starts 4 m along it and goes 5 m north (its own odometry
#: heads east: -90 deg relative heading); place 3 ("bench") is 3 m along route 2.
NET = build_network(
    [straight(1, 10.0), straight(2, 5.0)],
    [Place(3, "bench", 2, 3.0)],
    [Junction(7, 1, 4.0, 2, 0.0, relative_heading_deg=-90.0)],
)


def mission(leg: int, state: str = "running") -> MissionInfo:
    legs = (LegRecord(1, 0.0, 4.0, "forward"), LegRecord(2, 0.0, 3.0, "forward"))
    return MissionInfo(5, state, "zk", 3, 2, 3.0, legs, leg, 0.2, None, {})


class Feed:
    """A `NetworkFeed` the test sets."""

    def __init__(self) -> None:
        self.rev: Hashable = 0
        self.net: SceneNetwork | None = scene_network(NET, {})
        self.current: MissionInfo | None = None

    def revision(self) -> Hashable:
        return self.rev

    def network(self) -> SceneNetwork | None:
        return self.net

    def mission(self) -> MissionInfo | None:
        return self.current


@pytest.fixture
def shown() -> Iterator[tuple[LiveView, Feed]]:
    feed = Feed()
    live = LiveView(Telemetry(), rate_hz=30.0, layers=(NetworkLayer(feed, poll_s=0.02),))
    live.start()
    yield live, feed
    live.stop()


def _nodes(live: LiveView) -> dict[str, Any]:
    return dict(live.server.scene._handle_from_node_name)


def _drawn(live: LiveView, names: set[str], timeout_s: float = 5.0) -> dict[str, Any]:
    """The first snapshot of the scene's nodes that holds every one of `names`."""
    deadline = time.monotonic() + timeout_s
    while True:
        nodes = _nodes(live)
        if names <= set(nodes) or time.monotonic() > deadline:
            assert names <= set(nodes), sorted(names - set(nodes))
            return nodes
        time.sleep(0.02)


def _ends(handle: Any) -> tuple[list[float], list[float]]:
    """First and last (x, y) of a line-segments node."""
    pts = np.asarray(handle.points)
    return [round(float(v), 3) for v in pts[0, 0, :2]], [round(float(v), 3) for v in pts[-1, 1, :2]]


def test_without_ground_truth_the_map_frame_is_drawn_from_the_first_pose() -> None:
    turned = RouteShape(1, "r1", np.array([0.0, 2.0]),
                        np.array([[1.0, 1.0, math.pi / 2], [1.0, 3.0, math.pi / 2]]))  # fmt: skip
    net = build_network([turned], [], [])
    drawn = scene_network(net, {1: None})
    assert np.allclose(drawn.paths[1], [[0.0, 0.0], [2.0, 0.0]])
    truth = np.array([[5.0, 5.0], [5.0, 7.0]])
    assert np.allclose(scene_network(net, {1: truth}).paths[1], truth)  # the simulator's
    assert scene_network(net, {1: np.full((2, 2), np.nan)}).paths[1][1] == pytest.approx([2, 0])


def test_every_route_junction_place_and_the_mission_plan_are_drawn(
    shown: tuple[LiveView, Feed],
) -> None:
    live, feed = shown
    # one snapshot holding all of it: the drawing thread adds the places and their labels,
    # then the junctions, so a label alone does not say the junctions are there yet
    network = {"/network/routes/1", "/network/routes/2", "/network/junctions",
               "/network/places", "/network/labels/place_3"}  # fmt: skip
    nodes = _drawn(live, network)
    assert _ends(nodes["/network/routes/1"]) == ([0.0, 0.0], [10.0, 0.0])
    assert _ends(nodes["/network/routes/2"]) == ([4.0, 0.0], [4.0, 5.0])  # chained, north
    junctions = np.asarray(nodes["/network/junctions"].points)
    assert junctions[:, :2].tolist() == [[4.0, 0.0]]
    places = np.asarray(nodes["/network/places"].points)[:, :2].round(3).tolist()
    assert sorted(places) == sorted([[0.0, 0.0], [10.0, 0.0], [4.0, 0.0], [4.0, 5.0], [4.0, 3.0]])
    assert nodes["/network/labels/place_3"].text == "bench"
    assert not any(n.startswith("/network/plan/") for n in nodes)

    feed.current = mission(leg=0)  # a mission sets off: both legs, the first one current
    plan = {"/network/plan/leg_0", "/network/plan/leg_1", "/network/plan/current",
            "/network/plan/goal"}  # fmt: skip
    nodes = _drawn(live, plan)  # one snapshot holding them all (a busy VM redraws slowly)
    assert _ends(nodes["/network/plan/leg_0"]) == ([0.0, 0.0], [4.0, 0.0])
    assert _ends(nodes["/network/plan/leg_1"]) == ([4.0, 0.0], [4.0, 3.0])
    assert _ends(nodes["/network/plan/current"]) == ([0.0, 0.0], [4.0, 0.0])
    assert tuple(nodes["/network/plan/goal"].position[:2]) == pytest.approx((4.0, 3.0))

    feed.current = mission(leg=1)  # handed over at the junction: the second leg is current
    def current_is_leg_1() -> bool:  # the plan is cleared and drawn again: wait it out
        handle = _nodes(live).get("/network/plan/current")
        return handle is not None and _ends(handle) == ([4.0, 0.0], [4.0, 3.0])

    assert _wait(current_is_leg_1)

    feed.current = mission(leg=1, state="completed")  # ended: the plan goes
    assert _wait(lambda: not any(n.startswith("/network/plan/") for n in _nodes(live)))

    feed.net, feed.rev = scene_network(build_network([straight(1, 10.0)], [], []), {}), 1
    assert _wait(lambda: "/network/labels/place_3" not in _nodes(live))  # route 2 deleted
    nodes = _nodes(live)
    assert "/network/routes/1" in nodes and "/network/junctions" not in nodes
    assert "/network/routes/2" not in nodes
    assert live.errors == 0
