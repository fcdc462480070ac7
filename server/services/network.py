"""`NetworkService`: places, junctions, the map and plans over the network of taught routes.

- **Places** are named points on routes (`add_place`), or where the robot is now
  (`add_place_here`: the camera image localised on every route, the most confident match
  wins; `NotAtStart`, a 409 with a hint, when it is on none).
- **Junctions** are found by `scan(route_id)`: frames of the route (its first metre closely,
  then samples along it) localised on every other complete route's references, and the
  other routes' frames on its references (`core.global_localisation`), grouped and merged
  by `core.junctions`. The scan replaces the junctions found automatically before for that
  route; those the operator added, or removed (`remove_junction`), stay as they are, and a
  removed one is not found again. `scan_later` queues a scan on the service's own thread:
  the console hooks it where a teach finishes and where references are selected.
- **The map** (`network`) and **plans** (`plan`): `core.network`, on the taught odometry of
  every complete route (distances on the navigator's axis, `metrics.route_distances_m`).

Missions are planned here, not executed (the executor is the next part).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from core.global_localisation import Localisation, LocaliseParams, RouteIndex, localise, wrap_deg
from core.junction_check import Checked, JunctionCheckParams, check_junctions
from core.junctions import (
    JunctionParams,
    Match,
    beside,
    junctions_of,
    merge,
    near,
    off_the_end,
    relative_heading_deg,
    sample_distances,
    stretches,
)
from core.network import (
    Direction,
    Junction,
    Network,
    NoPath,
    Place,
    Plan,
    RouteShape,
    build_network,
    plan_path,
)
from core.params import NavParams
from core.route import Route
from core.start_stretch import localise_on_stretch
from server.services import references as refs
from server.services.errors import Conflict, InvalidRequest, NotAtStart, NotFound, ServiceError
from server.services.metrics import route_distances_m
from server.services.routes import _found
from server.store import RecordNotFound, RouteStore, StoreError, TeachFrames
from server.store.network import JunctionRecord, JunctionSource, NetworkTables, PlaceRecord

log = logging.getLogger(__name__)

#: Reference sets whose coarse index is kept (each ~12 MB per km of route).
INDEX_CACHE = 8
#: How often a queued scan looks whether the run it waits for has ended (s, wall clock).
SCAN_POLL_S = 0.5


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
    """The network of routes (see the module docstring).

    Parameters
    ----------
    store:
        The route database.
    nav_params:
        Navigation parameters (the localisation's image parameters).
    recent_panorama:
        The newest camera panorama (for `add_place_here` and plans from where the robot is).
    busy:
        Whether a run is active: a queued scan waits until it is not (the scan's ICC would
        take CPU from the control loop).
    junction_params, localise_params:
        Tuning of the junction scan and of the localisation; default theirs.
    """

    def __init__(
        self,
        store: RouteStore,
        nav_params: NavParams,
        *,
        recent_panorama: Callable[[], NDArray[np.uint8]],
        busy: Callable[[], bool] = lambda: False,
        junction_params: JunctionParams | None = None,
        localise_params: LocaliseParams | None = None,
    ) -> None:
        self.store = store
        self._busy = busy
        self.tables = NetworkTables(store)
        self.nav_params = nav_params
        self.junction_params = junction_params if junction_params is not None else JunctionParams()
        self.localise_params = localise_params if localise_params is not None else LocaliseParams()
        self._recent_panorama = recent_panorama
        self._lock = threading.Lock()
        self._indexes: OrderedDict[int, tuple[Route, RouteIndex]] = OrderedDict()
        self._scans: ThreadPoolExecutor | None = None
        self._pending: list[Future[list[JunctionRecord]]] = []
        self.junction_check = JunctionCheckParams()
        self._rejected: list[Checked] = []

    def close(self) -> None:
        """Stop taking scans; wait for the running one. Idempotent."""
        with self._lock:
            scans, self._scans = self._scans, None
        if scans is not None:
            scans.shutdown(wait=True, cancel_futures=True)

    # ------------------------------------------------------------------ places
    def places(self) -> list[PlaceRecord]:
        return self.tables.places()

    def add_place(self, name: str, route_id: int, distance_m: float) -> PlaceRecord:
        """Name the point `distance_m` (m) along route `route_id` (a complete route)."""
        name = _check_name(name)
        length = self._complete_length(route_id)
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
        for route_id, set_id in self._routes_with_references():
            try:
                route, index = self._loaded(set_id)
                found = localise_on_stretch(
                    route, image, self.nav_params, index=index, settings=self.localise_params
                )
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
        elif not self._routes_with_references():
            detail = "no route has references yet: select them first"
        raise NotAtStart(
            detail,
            hint="Drive the robot onto a taught route (teleop), facing along or back along "
            "it, then try again.",
        )

    # ------------------------------------------------------------------ junctions
    def junctions(self) -> list[JunctionRecord]:
        return self.tables.junctions()

    def add_junction(
        self,
        route_a: int,
        distance_a_m: float,
        route_b: int,
        distance_b_m: float,
        relative_heading_deg: float,
        *,
        force: bool = False,
    ) -> JunctionRecord:
        """The operator says (route A at a m) is (route B at b m), A's direction of travel
        there `relative_heading_deg` from B's: kept as it is by every scan, and the first
        junction the map check takes (`core.junction_check`). `Conflict` when the routes are
        joined there already, or (unless `force`) when the map the other junctions make puts
        its two ends further apart than the check allows."""
        if route_a == route_b:
            raise InvalidRequest("a junction joins two different routes")
        for route_id, distance_m in ((route_a, distance_a_m), (route_b, distance_b_m)):
            length = self._complete_length(route_id)
            if not 0.0 <= distance_m <= length + 1e-6:
                raise InvalidRequest(
                    f"route {route_id}'s distance must be between 0 and its length "
                    f"{length:.2f} m, got {distance_m!r}"
                )
        if not math.isfinite(relative_heading_deg):
            raise InvalidRequest(
                f"relative_heading_deg must be finite, got {relative_heading_deg!r}"
            )
        here = Junction(-1, route_a, distance_a_m, route_b, distance_b_m, relative_heading_deg)
        joined = [j for j in self.tables.junctions()
                  if near(_as_match(here), (j.route_a, j.distance_a_m, j.route_b, j.distance_b_m),
                          self.junction_params.separation_m)]  # fmt: skip
        if joined:
            raise Conflict(f"routes {route_a} and {route_b} are joined there already "
                           f"(junction {joined[0].id})")  # fmt: skip
        if not force:
            others = [(_junction(j), math.inf if j.source == "operator" else j.confidence)
                      for j in self.tables.junctions()]  # fmt: skip
            verdict = check_junctions(
                self._shapes(), [*others, (here, -math.inf)], self.junction_check
            )[-1]
            if not verdict.kept:
                raise Conflict(
                    f"on the map the other junctions make, route {route_a} at "
                    f"{distance_a_m:.1f} m and route {route_b} at {distance_b_m:.1f} m lie "
                    f"{verdict.residual_m:.1f} m apart (at most {verdict.allowed_m:.1f} m): "
                    "remove the wrong junction first, or add this one with \"force\": true"
                )
        with _found():
            return self.tables.add_junction(
                route_a, distance_a_m, route_b, distance_b_m,
                relative_heading_deg=wrap_deg(relative_heading_deg), confidence=1.0,
                source="operator",
            )  # fmt: skip

    def remove_junction(self, junction_id: int) -> None:
        """The operator says it is wrong: removed, and never found again."""
        with _found():
            self.tables.remove_junction(junction_id)

    @property
    def scanning(self) -> bool:
        """A junction scan is queued or running."""
        with self._lock:
            self._pending = [f for f in self._pending if not f.done()]
            return bool(self._pending)

    def scan_later(self, route_id: int, source: JunctionSource = "scan") -> None:
        """Queue `scan(route_id)` on the service's scan thread (errors are logged)."""
        with self._lock:
            if self._scans is None:
                self._scans = ThreadPoolExecutor(1, thread_name_prefix="junction-scan")
            future = self._scans.submit(self._scan_logged, route_id, source)
            self._pending.append(future)

    def wait_scans(self, timeout_s: float | None = None) -> bool:
        """Wait for the queued scans; whether they all ended within `timeout_s`."""
        with self._lock:
            pending = list(self._pending)
        for future in pending:
            try:
                future.result(timeout=timeout_s)
            except TimeoutError:
                return False
        return True

    def _scan_logged(self, route_id: int, source: JunctionSource) -> list[JunctionRecord]:
        while self._busy():
            with self._lock:
                if self._scans is None:  # closing
                    return []
            time.sleep(SCAN_POLL_S)
        try:
            return self.scan(route_id, source)
        except (ServiceError, StoreError) as error:
            log.info("junction scan of route %s skipped: %s", route_id, error)
        except Exception:
            log.exception("junction scan of route %s failed", route_id)
        return []

    def scan(self, route_id: int, source: JunctionSource = "scan") -> list[JunctionRecord]:
        """Find the junctions of route `route_id` with every other complete route and store
        them in place of those found automatically before (see the module docstring)."""
        self._complete_length(route_id)
        with_refs = dict(self._routes_with_references())
        others = [r.id for r in self.store.routes() if r.complete and r.id != route_id]
        frames = self._frames(route_id)
        found: list[Match] = []
        for other in others:
            pair: list[Match] = []
            if other in with_refs:  # this route's frames on the other's references
                pair += self._scan_pair(route_id, frames, other, with_refs[other])
            if route_id in with_refs:  # the other's frames on this route's references
                other_frames = self._frames(other)
                pair += [
                    m.flipped()
                    for m in self._scan_pair(other, other_frames, route_id, with_refs[route_id])
                ]
            found += merge(pair, self.junction_params)
        kept = [
            (j.route_a, j.distance_a_m, j.route_b, j.distance_b_m)
            for j in self.tables.junctions(removed=True)
            if j.removed or j.source == "operator"
        ]
        sep = self.junction_params.separation_m
        new = [
            JunctionRecord(
                0,
                m.route_a,
                m.distance_a_m,
                m.route_b,
                m.distance_b_m,
                m.relative_heading_deg,
                m.margin,
                source,
                0.0,
            )
            for m in found
            if not any(near(m, k, sep) for k in kept)
        ]
        return self.tables.replace_found_junctions([route_id], self.held_by_map(route_id, new))

    def held_by_map(self, route_id: int, new: list[JunctionRecord]) -> list[JunctionRecord]:
        """The `new` junctions of route `route_id` that the map of the others holds
        (`core.junction_check`; the operator's first, then by confidence); the rest are
        left out and kept in `rejected` (with why) until the next scan of the route."""
        stays = [
            j for j in self.tables.junctions()
            if j.source == "operator" or route_id not in (j.route_a, j.route_b)
        ]  # fmt: skip
        trusted = [(_junction(j), math.inf if j.source == "operator" else j.confidence)
                   for j in stays]  # fmt: skip
        candidates = [(replace(_junction(j), id=-1 - k), j.confidence) for k, j in enumerate(new)]
        verdicts = check_junctions(self._shapes(), trusted + candidates, self.junction_check)
        out = {-1 - c.junction.id for c in verdicts if c.kept and c.junction.id < 0}
        rejected = [c for c in verdicts if not c.kept and c.junction.id < 0]
        for c in rejected:
            j = c.junction
            log.warning(
                "junction route %d at %.1f m = route %d at %.1f m left out: on the map its "
                "ends lie %.1f m apart (at most %.1f m)", j.route_a, j.distance_a_m,
                j.route_b, j.distance_b_m, c.residual_m, c.allowed_m,
            )  # fmt: skip
        with self._lock:
            self._rejected = [c for c in self._rejected
                              if route_id not in (c.junction.route_a, c.junction.route_b)]
            self._rejected += rejected  # fmt: skip
        return [j for k, j in enumerate(new) if k in out]

    @property
    def rejected(self) -> list[Checked]:
        """Junctions the scans found but the map could not hold (`core.junction_check`),
        since each route's last scan."""
        with self._lock:
            return list(self._rejected)

    def _scan_pair(
        self, a_id: int, frames: tuple[TeachFrames, NDArray[np.float64]], b_id: int, b_set: int
    ) -> list[Match]:
        """Junction matches of route A's frames on route B: the samples, then finer samples
        around each stretch found."""
        p = self.junction_params
        _, dist = frames
        route_b, index_b = self._loaded(b_set)

        def match(d: float) -> Match:
            return self._match(a_id, frames, d, b_id, route_b, index_b)

        length_a, length_b = float(dist[-1]), float(route_b.length_m)

        def keep(ms: list[Match]) -> list[Match]:
            return [m for m in ms if not off_the_end(m, length_a, length_b, p)]

        coarse = keep([match(d) for d in sample_distances(length_a, p)])
        fine: list[Match] = []
        for stretch in stretches(coarse, p):
            for centre in {stretch[0].distance_a_m, stretch[-1].distance_a_m}:
                ds = np.arange(centre - p.refine_window_m, centre + p.refine_window_m, p.refine_m)
                fine += keep([match(float(d)) for d in ds if 0.0 <= d <= length_a])
        found = [j for s in stretches(coarse + fine, p) for j in junctions_of(s, p)]
        return [j for j in found if not beside(j, p)]

    def _match(
        self,
        a_id: int,
        frames: tuple[TeachFrames, NDArray[np.float64]],
        distance_m: float,
        b_id: int,
        route_b: Route,
        index_b: RouteIndex,
    ) -> Match:
        teach, dist = frames
        i = int(np.clip(np.searchsorted(dist, distance_m), 0, len(dist) - 1))
        pano = self.store.teach_image(a_id, int(teach.seq[i]))
        found = localise(
            route_b, pano, self.nav_params, index=index_b, settings=self.localise_params
        )
        # no other place at all (the fine references of every candidate fell within 3 m of
        # the best: a stretch of alike views) is an unknown margin (`core.junctions.alike`),
        # not a margin of peak + 1: on the campus two wrong junctions came from such frames
        # with "confidence 1.00"
        margin = min(found.margin, 1.0) if math.isfinite(found.second_distance_m) else math.nan
        return Match(
            a_id, float(dist[i]), b_id, found.distance_m,
            relative_heading_deg(found.direction, found.heading_deg), found.peak,
            margin, found.parallax_deg,
        )  # fmt: skip

    # ------------------------------------------------------------------ map and plans
    def revision(self) -> Hashable:
        """Changes whenever a complete route, a place or a junction does (a few small
        queries: cheap enough to poll)."""
        routes = tuple((r.id, r.complete) for r in self.store.routes())
        return routes, tuple(self.tables.places()), tuple(self.tables.junctions())

    def network(self) -> Network:
        """The map of every complete route with its places and junctions."""
        places = [Place(p.id, p.name, p.route_id, p.distance_m) for p in self.tables.places()]
        junctions = [_junction(j) for j in self.tables.junctions()]
        return build_network(list(self._shapes().values()), places, junctions)

    def _shapes(self) -> dict[int, RouteShape]:
        """The taught odometry of every complete route, by route id."""
        shapes = {}
        for record in self.store.routes():
            if not record.complete:
                continue
            try:
                teach, dist = self._frames(record.id)
            except (NotFound, InvalidRequest):
                continue
            poses = teach.poses.astype(np.float64)
            shapes[record.id] = RouteShape(record.id, record.name, dist, poses)
        return shapes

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

    # ------------------------------------------------------------------ helpers
    def _complete_length(self, route_id: int) -> float:
        with _found():
            record = self.store.route(route_id)
        if not record.complete:
            raise Conflict(f"route {route_id} is incomplete: teach it again")
        return float(self._frames(route_id)[1][-1])

    def _frames(self, route_id: int) -> tuple[TeachFrames, NDArray[np.float64]]:
        """The teaching frames (no images) and their route distances (m)."""
        with _found():
            teach = self.store.teach_frames(route_id, images=False)
        if len(teach) < 2:
            raise InvalidRequest(f"route {route_id} has {len(teach)} frames; at least 2 needed")
        return teach, route_distances_m(teach.wheels)

    def _routes_with_references(self) -> list[tuple[int, int]]:
        out = []
        for record in self.store.routes():
            if record.complete:
                ref = self.store.latest_reference_set(record.id, entries=False)
                if ref is not None:
                    out.append((record.id, ref.id))
        return out

    def _loaded(self, set_id: int) -> tuple[Route, RouteIndex]:
        """The route of reference set `set_id` and its coarse index (kept for the next
        query: a reference set never changes)."""
        with self._lock:
            hit = self._indexes.get(set_id)
            if hit is not None:
                self._indexes.move_to_end(set_id)
                return hit
        route = refs.load_route(self.store, set_id)
        index = RouteIndex(route, self.nav_params, self.localise_params)
        with self._lock:
            self._indexes[set_id] = (route, index)
            while len(self._indexes) > INDEX_CACHE:
                self._indexes.popitem(last=False)
        return route, index


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not name.strip():
        raise InvalidRequest("a place name must be a non-empty string")
    if len(name.strip()) > 200:
        raise InvalidRequest("a place name must be at most 200 characters")
    return name.strip()


def _junction(j: JunctionRecord) -> Junction:
    return Junction(
        j.id, j.route_a, j.distance_a_m, j.route_b, j.distance_b_m, j.relative_heading_deg
    )


def _as_match(j: Junction) -> Match:
    return Match(j.route_a, j.distance_a_m, j.route_b, j.distance_b_m, j.relative_heading_deg,
                 1.0, 1.0)  # fmt: skip
