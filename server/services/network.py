"""`NetworkService`: places, the map and plans over the network of taught routes.

- **Places** are named points on routes (`add_place`), or where the robot is now
  (`add_place_here`: the camera image localised on every route, the most confident match
  wins; `NotAtStart`, a 409 with a hint, when it is on none).
- **The map** (`network`) and **plans** (`plan`): `core.network`, on the taught odometry of
  every complete route (`network_data.NetworkData`) and the junctions in force
  (`junctions.JunctionService` finds and keeps them).

Missions are planned here, executed by `missions.MissionController`.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.global_localisation import Localisation
from core.network import Direction, Network, NoPath, Place, Plan, build_network, plan_path
from core.start_stretch import localise_on_stretch
from server.services.errors import Conflict, InvalidRequest, NotAtStart, NotFound
from server.services.network_data import NetworkData, as_junction
from server.services.routes import _found
from server.store import RecordNotFound
from server.store.network import PlaceRecord


@dataclass(frozen=True, slots=True)
class Located:
    """Where the robot was found on the network: `route_id` and its `found` localisation."""

    route_id: int
    found: Localisation


@dataclass(frozen=True, slots=True)
class PlannedMission:
    """A plan from `start` (route_id, distance_m, facing) to `goal` (route_id, distance_m);
    `located` when the start is where the robot was found."""

    start: tuple[int, float, Direction | None]
    goal: tuple[int, float]
    goal_place_id: int | None
    plan: Plan
    located: Located | None


class NetworkService:
    """Places, the map and plans (see the module docstring).

    Parameters
    ----------
    data:
        The network's view of the route database.
    recent_panorama:
        The newest camera panorama (for `add_place_here` and plans from where the robot is).
    """

    def __init__(
        self, data: NetworkData, *, recent_panorama: Callable[[], NDArray[np.uint8]]
    ) -> None:
        self.data = data
        self.tables = data.tables
        self._recent_panorama = recent_panorama

    # ------------------------------------------------------------------ places
    def places(self) -> list[PlaceRecord]:
        return self.tables.places()

    def add_place(self, name: str, route_id: int, distance_m: float) -> PlaceRecord:
        """Name the point `distance_m` (m) along route `route_id` (a complete route)."""
        name = _check_name(name)
        length = self.data.complete_length(route_id)
        if not 0.0 <= distance_m <= length + 1e-6:
            raise InvalidRequest(
                f"distance_m must be between 0 and route {route_id}'s length {length:.2f} m, "
                f"got {distance_m!r}"
            )
        with _found():
            return self.tables.add_place(name, route_id, min(distance_m, length))

    def add_place_here(self, name: str) -> tuple[PlaceRecord, Located]:
        """Name where the robot is (`NotAtStart` when it is on no route)."""
        name = _check_name(name)
        here = self.locate()
        return self.add_place(name, here.route_id, here.found.distance_m), here

    def delete_place(self, place_id: int) -> None:
        with _found():
            self.tables.delete_place(place_id)

    # ------------------------------------------------------------------ where is the robot
    def locate(self, panorama: NDArray[np.uint8] | None = None) -> Located:
        """The camera image (or `panorama`) localised on every complete route with
        references; the most confident match on a route wins. `NotAtStart` (409, with a
        hint) when it is on none."""
        image = self._recent_panorama() if panorama is None else panorama
        best: Located | None = None
        nearest: Located | None = None
        for route_id, set_id in self.data.routes_with_references():
            try:
                route, index = self.data.loaded(set_id)
                found = localise_on_stretch(
                    route, image, self.data.nav_params, index=index,
                    settings=self.data.localise_params,
                )  # fmt: skip
            except (ValueError, NotFound, RecordNotFound):
                continue  # another camera geometry, or deleted meanwhile
            here = Located(route_id, found)
            if nearest is None or found.peak > nearest.found.peak:
                nearest = here
            if found.on_route and (best is None or found.margin > best.found.margin):
                best = here
        if best is not None:
            return best
        detail = "the robot is on no taught route: the camera image matches no place clearly"
        if nearest is not None:
            detail += (
                f" (best: route {nearest.route_id} at {nearest.found.distance_m:.1f} m, score "
                f"{nearest.found.peak:.2f}, margin {nearest.found.margin:.2f})"
            )
        elif not self.data.routes_with_references():
            detail = "no route has references yet: select them first"
        raise NotAtStart(
            detail,
            hint="Drive the robot onto a taught route (teleop), facing along or back along "
            "it, then try again.",
        )

    # ------------------------------------------------------------------ map and plans
    def revision(self) -> Hashable:
        """Changes whenever a complete route, a place or a junction does (a few small
        queries: cheap enough to poll)."""
        routes = tuple((r.id, r.complete) for r in self.data.store.routes())
        return routes, tuple(self.tables.places()), tuple(self.tables.junctions())

    def network(self) -> Network:
        """The map of every complete route with its places and junctions."""
        places = [Place(p.id, p.name, p.route_id, p.distance_m) for p in self.tables.places()]
        junctions = [as_junction(j) for j in self.tables.junctions()]
        return build_network(list(self.data.shapes().values()), places, junctions)

    def plan(
        self,
        *,
        goal_place_id: int | None = None,
        goal: tuple[int, float] | None = None,
        start: tuple[int, float, Direction | None] | None = None,
        turn_penalty_m: float | None = None,
    ) -> PlannedMission:
        """The shortest plan to a place or a (route_id, distance_m) goal, from `start`
        (route_id, distance_m, facing) or, without one, from where the robot is found."""
        if (goal_place_id is None) == (goal is None):
            raise InvalidRequest("give either goal_place_id or goal")
        if goal_place_id is not None:
            with _found():
                place = self.tables.place(goal_place_id)
            goal = (place.route_id, place.distance_m)
        assert goal is not None
        network = self.network()
        for route_id in (goal[0], *(() if start is None else (start[0],))):
            if route_id not in network.routes:
                raise NotFound(f"no complete route {route_id} in the network")
        located = None
        if start is None:
            located = self.locate()
            start = (located.route_id, located.found.distance_m, located.found.direction)
        try:
            plan = plan_path(
                network,
                (start[0], start[1]),
                goal,
                facing=start[2],
                **({} if turn_penalty_m is None else {"turn_penalty_m": turn_penalty_m}),
            )
        except NoPath as error:
            raise Conflict(str(error)) from error
        except ValueError as error:
            raise InvalidRequest(str(error)) from error
        return PlannedMission(start, goal, goal_place_id, plan, located)


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not name.strip():
        raise InvalidRequest("a place name must be a non-empty string")
    if len(name.strip()) > 200:
        raise InvalidRequest("a place name must be at most 200 characters")
    return name.strip()
