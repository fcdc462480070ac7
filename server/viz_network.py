"""The network of routes in the live view (issue 16): every taught route, its junctions and
places, and the active mission's plan with its current leg highlighted.

`NetworkLayer` is one part of the live view's scene (`server.viz.LiveView(layers=...)`):
the view's publisher thread calls `tick`, which asks its `NetworkFeed` at most every
`poll_s` whether the network changed (`revision`, cheap) and which mission is active; the
scene nodes are rebuilt only when either changed. Scene nodes (top-down, metres, z up):

- `/network/routes/<route_id>`: each route's taught path (grey line);
- `/network/places`, `/network/junctions`: points (white, violet); a label per named place
  (`/network/labels/place_<id>`);
- `/network/plan/leg_<i>`: each leg of the running mission (cyan), `/network/plan/current`
  the leg being driven (yellow, thicker, above), `/network/plan/goal` its goal (label).

Frames (`scene_network`): on the simulator, when every route of a connected group has
ground truth, the group is drawn where its routes really are (the world frame, like the
live view's own trails); otherwise in the map's chained odometry frame relative to the
group's first pose (as the live view draws a taught route from its first pose).
"""

from __future__ import annotations

import time
from collections.abc import Hashable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from core.network import Network, Transform2D, path_between
from server.services.missions import MissionController, MissionInfo
from server.services.network import NetworkService

F64 = NDArray[np.float64]

#: How often the layer asks its feed about the network and the mission (s, monotonic).
POLL_S = 0.5
ROUTE_RGB = (150, 150, 160)
PLACE_RGB = (240, 240, 240)
JUNCTION_RGB = (190, 90, 255)
PLAN_RGB = (0, 200, 220)
CURRENT_RGB = (255, 220, 0)
#: Heights (m) so the plan is drawn over the routes and under the robot.
Z_ROUTE, Z_PLAN, Z_CURRENT, Z_NODES = 0.005, 0.015, 0.025, 0.03


@dataclass(frozen=True, slots=True, eq=False)
class SceneNetwork:
    """A network as the scene draws it: `paths[route_id]` (M, 2) m, the route's taught path
    in the scene frame, sampled at `network.routes[route_id].distances_m`."""

    network: Network
    paths: Mapping[int, F64]

    def point_at(self, route_id: int, distance_m: float) -> tuple[float, float]:
        """(x_m, y_m) in the scene of `distance_m` (m, clamped) along route `route_id`."""
        p = path_between(self.network.routes[route_id].distances_m, self.paths[route_id],
                         distance_m, distance_m)  # fmt: skip
        return float(p[0, 0]), float(p[0, 1])

    def leg_path(self, route_id: int, from_m: float, to_m: float) -> F64:
        """(K, 2) the stretch of a route from `from_m` to `to_m` (m), in travel order."""
        return path_between(
            self.network.routes[route_id].distances_m, self.paths[route_id], from_m, to_m
        )


class NetworkFeed(Protocol):
    """What the layer reads (the runtime's network and missions, `server.app`); called
    from the live view's publisher thread."""

    def revision(self) -> Hashable:
        """Changes whenever a route, place or junction does (cheap: polled)."""
        ...

    def network(self) -> SceneNetwork | None: ...

    def mission(self) -> MissionInfo | None:
        """The active mission, or the last one started."""
        ...


def scene_network(network: Network, truth: Mapping[int, F64 | None]) -> SceneNetwork:
    """Each route's path in the scene (see the module docstring): `truth[route_id]` (M, 2)
    m, the simulator's true positions of the route's frames (None or not finite: none)."""
    paths: dict[int, F64] = {}
    for group in sorted(set(network.groups.values())):
        members = [r for r, g in network.groups.items() if g == group]
        known = {r: truth.get(r) for r in members}
        if all(_usable(known[r], network.routes[r].distances_m.shape[0]) for r in members):
            paths |= {r: np.asarray(known[r], dtype=np.float64).reshape(-1, 2) for r in members}
            continue
        x0, y0, th0 = network.routes[group].poses[0]  # the group frame's origin route
        inverse = Transform2D(-float(th0))
        for r in members:
            moved = network.world_path(r) - np.array([x0, y0])
            paths[r] = np.array([inverse.apply(float(x), float(y)) for x, y in moved],
                                dtype=np.float64).reshape(-1, 2)  # fmt: skip
    return SceneNetwork(network, paths)


def _usable(xy: F64 | None, rows: int) -> bool:
    if xy is None:
        return False
    arr = np.asarray(xy, dtype=np.float64)
    return arr.shape == (rows, 2) and bool(np.all(np.isfinite(arr)))


def segments(points_xy: F64, z: float) -> NDArray[np.float32]:
    """A polyline (N, 2) m at height `z` as viser line segments (N-1, 2, 3)."""
    p = np.column_stack([points_xy, np.full(len(points_xy), z)]).astype(np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)


def mission_key(mission: MissionInfo | None) -> Hashable:
    """What the drawn plan depends on: a running mission's id, legs and current leg."""
    if mission is None or mission.state != "running":
        return None
    legs = tuple((g.route_id, g.from_m, g.to_m) for g in mission.plan)
    return (mission.id, legs, mission.leg)


class NetworkLayer:
    """The network and the mission's plan in the live view (see the module docstring).

    Parameters
    ----------
    feed:
        Where the network and the mission come from.
    poll_s:
        Minimum time between two questions to the feed (s, monotonic).
    """

    def __init__(self, feed: NetworkFeed, *, poll_s: float = POLL_S) -> None:
        self.feed = feed
        self.poll_s = poll_s
        self.scene: Any = None
        self.nodes: dict[str, Any] = {}  # scene name -> handle, of the routes/places/labels
        self.plan_nodes: dict[str, Any] = {}
        self.shown: SceneNetwork | None = None
        self._revision: Hashable = object()  # never equal: the first tick draws
        self._mission: Hashable = None
        self._next_poll = 0.0

    def build(self, server: Any) -> None:
        """Attach to the live view's viser server (its handles are created on `tick`)."""
        self.scene = server.scene

    def tick(self, now_s: float | None = None) -> bool:
        """Redraw what changed since the last poll; True when the scene changed."""
        now = time.monotonic() if now_s is None else now_s
        if self.scene is None or now < self._next_poll:
            return False
        self._next_poll = now + self.poll_s
        changed = False
        revision = self.feed.revision()
        if revision != self._revision:
            self._draw_network(self.feed.network())
            self._revision = revision
            self._mission = object()  # the plan's paths depend on the routes
            changed = True
        mission = self.feed.mission()
        key = mission_key(mission)
        if key != self._mission:
            self._draw_plan(mission if key is not None else None)
            self._mission = key
            changed = True
        return changed

    # ------------------------------------------------------------------ drawing
    def _draw_network(self, shown: SceneNetwork | None) -> None:
        _clear(self.nodes)
        self.shown = shown
        if shown is None:
            return
        s, net = self.scene, shown.network
        for route_id, path in shown.paths.items():
            if len(path) >= 2:
                self.nodes[f"/network/routes/{route_id}"] = s.add_line_segments(
                    f"/network/routes/{route_id}", segments(path, Z_ROUTE), ROUTE_RGB,
                    thickness=2.5, thickness_units="screen",
                )  # fmt: skip
        for kind, rgb, size in (("place", PLACE_RGB, 0.18), ("junction", JUNCTION_RGB, 0.3)):
            nodes = [n for n in net.nodes if n.kind == kind]
            if not nodes:
                continue
            xy = np.array([shown.point_at(*n.stops[0]) for n in nodes], dtype=np.float64)
            pts = np.column_stack([xy, np.full(len(xy), Z_NODES)]).astype(np.float32)
            name = f"/network/{kind}s"
            self.nodes[name] = s.add_point_cloud(
                name, pts, np.tile(np.array([rgb], np.uint8), (len(pts), 1)),
                point_size=size, point_shape="circle", precision="float32",
            )  # fmt: skip
            for n, (x, y) in zip(nodes, xy, strict=True):
                if n.place_id is not None:
                    label = f"/network/labels/place_{n.place_id}"
                    self.nodes[label] = s.add_label(
                        label, n.name, position=(float(x), float(y), Z_NODES),
                        font_screen_scale=0.7,
                    )  # fmt: skip

    def _draw_plan(self, mission: MissionInfo | None) -> None:
        _clear(self.plan_nodes)
        shown = self.shown
        if mission is None or shown is None:
            return
        s = self.scene
        drawn = [(i, g) for i, g in enumerate(mission.plan) if g.route_id in shown.paths]
        for i, g in drawn:
            path = shown.leg_path(g.route_id, g.from_m, g.to_m)
            name = f"/network/plan/leg_{i}"
            self.plan_nodes[name] = s.add_line_segments(
                name, segments(path, Z_PLAN), PLAN_RGB, thickness=5.0, thickness_units="screen"
            )
            if i == mission.leg:
                self.plan_nodes["/network/plan/current"] = s.add_line_segments(
                    "/network/plan/current", segments(path, Z_CURRENT), CURRENT_RGB,
                    thickness=8.0, thickness_units="screen",
                )  # fmt: skip
        if mission.goal_route_id in shown.paths:
            x, y = shown.point_at(mission.goal_route_id, mission.goal_distance_m)
            self.plan_nodes["/network/plan/goal"] = s.add_label(
                "/network/plan/goal", f"goal of mission {mission.id}",
                position=(x, y, Z_NODES), font_screen_scale=0.8,
            )  # fmt: skip


def _clear(handles: dict[str, Any]) -> None:
    for handle in handles.values():
        handle.remove()
    handles.clear()


class ServicesFeed:
    """The `NetworkFeed` of the runtime: its `NetworkService` and `MissionController`; on
    the simulator each route's ground truth from its teaching frames."""

    def __init__(self, network: NetworkService, missions: MissionController) -> None:
        self._network = network
        self._missions = missions

    def revision(self) -> Hashable:
        return self._network.revision()

    def network(self) -> SceneNetwork:
        net = self._network.network()
        store = self._network.data.store
        truth = {r: store.teach_frames(r, images=False).truth[:, :2] for r in net.routes}
        return scene_network(net, truth)

    def mission(self) -> MissionInfo | None:
        return self._missions.current()
