"""`JunctionService`: the junctions between taught routes, found by scans, added or removed
by the operator, held to the map.

- **Scans** (`scan(route_id)`): frames of the route (its first metre closely, then samples
  along it) localised on every other complete route's references, and the other routes'
  frames on its references (`core.global_localisation`), grouped and merged by
  `core.junctions`. The scan replaces the junctions found automatically before for that
  route; those the operator added, or removed (`remove`), stay as they are, and a removed
  one is not found again. `scan_later` queues a scan on the service's own thread (after a
  run has ended: its ICC would take CPU from the control loop); the console hooks it where
  a teach finishes and where references are selected.
- **The map check** (`held_by_map`, `core.junction_check`): a junction found is kept only
  where the map the others make puts its two ends close; the rest are in `rejected`.
- **The operator** adds a junction (`add`, refused when the routes are joined there
  already or, unless forced, when the map disagrees) or removes a wrong one (`remove`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from core.global_localisation import RouteIndex, localise, wrap_deg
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
from core.network import Junction
from core.route import Route
from server.services.errors import Conflict, InvalidRequest, ServiceError
from server.services.network_data import NetworkData, as_junction
from server.services.routes import _found
from server.store import StoreError, TeachFrames
from server.store.network import JunctionRecord, JunctionSource

log = logging.getLogger(__name__)

#: How often a queued scan looks whether the run it waits for has ended (s, wall clock).
SCAN_POLL_S = 0.5


class JunctionService:
    """The network's junctions (see the module docstring).

    Parameters
    ----------
    data:
        The network's view of the route database.
    busy:
        Whether a run is active: a queued scan waits until it is not.
    params:
        Tuning of the scan; default its own.
    """

    def __init__(
        self,
        data: NetworkData,
        *,
        busy: Callable[[], bool] = lambda: False,
        params: JunctionParams | None = None,
    ) -> None:
        self.data = data
        self.params = params if params is not None else JunctionParams()
        self.check = JunctionCheckParams()
        self._busy = busy
        self._lock = threading.Lock()
        self._scans: ThreadPoolExecutor | None = None
        self._pending: list[Future[list[JunctionRecord]]] = []
        self._rejected: list[Checked] = []

    def close(self) -> None:
        """Stop taking scans; wait for the running one. Idempotent."""
        with self._lock:
            scans, self._scans = self._scans, None
        if scans is not None:
            scans.shutdown(wait=True, cancel_futures=True)

    # ------------------------------------------------------------------ the operator's
    def in_force(self) -> list[JunctionRecord]:
        """The junctions in force (not removed)."""
        return self.data.tables.junctions()

    def add(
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
            length = self.data.complete_length(route_id)
            if not 0.0 <= distance_m <= length + 1e-6:
                raise InvalidRequest(
                    f"route {route_id}'s distance must be between 0 and its length "
                    f"{length:.2f} m, got {distance_m!r}"
                )
        if not math.isfinite(relative_heading_deg):
            raise InvalidRequest(
                f"relative_heading_deg must be finite, got {relative_heading_deg!r}"
            )
        tables = self.data.tables
        here = Junction(-1, route_a, distance_a_m, route_b, distance_b_m, relative_heading_deg)
        joined = [j for j in tables.junctions()
                  if near(_as_match(here), (j.route_a, j.distance_a_m, j.route_b, j.distance_b_m),
                          self.params.separation_m)]  # fmt: skip
        if joined:
            raise Conflict(f"routes {route_a} and {route_b} are joined there already "
                           f"(junction {joined[0].id})")  # fmt: skip
        if not force:
            others = [(as_junction(j), math.inf if j.source == "operator" else j.confidence)
                      for j in tables.junctions()]  # fmt: skip
            verdict = check_junctions(self.data.shapes(), [*others, (here, -math.inf)], self.check)[
                -1
            ]
            if not verdict.kept:
                raise Conflict(
                    f"on the map the other junctions make, route {route_a} at "
                    f"{distance_a_m:.1f} m and route {route_b} at {distance_b_m:.1f} m lie "
                    f"{verdict.residual_m:.1f} m apart (at most {verdict.allowed_m:.1f} m): "
                    'remove the wrong junction first, or add this one with "force": true'
                )
        with _found():
            added = tables.add_junction(
                route_a, distance_a_m, route_b, distance_b_m,
                relative_heading_deg=wrap_deg(relative_heading_deg), confidence=1.0,
                source="operator",
            )  # fmt: skip
        return added  # `rejected` no longer lists it: it is in force

    def remove(self, junction_id: int) -> None:
        """The operator says it is wrong: removed, and never found again."""
        with _found():
            self.data.tables.remove_junction(junction_id)

    # ------------------------------------------------------------------ scans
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
        data = self.data
        data.complete_length(route_id)
        with_refs = dict(data.routes_with_references())
        others = [r.id for r in data.store.routes() if r.complete and r.id != route_id]
        frames = data.frames(route_id)
        found: list[Match] = []
        for other in others:
            pair: list[Match] = []
            if other in with_refs:  # this route's frames on the other's references
                pair += self._scan_pair(route_id, frames, other, with_refs[other])
            if route_id in with_refs:  # the other's frames on this route's references
                other_frames = data.frames(other)
                pair += [
                    m.flipped()
                    for m in self._scan_pair(other, other_frames, route_id, with_refs[route_id])
                ]
            found += merge(pair, self.params)
        kept = [
            (j.route_a, j.distance_a_m, j.route_b, j.distance_b_m)
            for j in data.tables.junctions(removed=True)
            if j.removed or j.source == "operator"
        ]
        sep = self.params.separation_m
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
        return data.tables.replace_found_junctions([route_id], self.held_by_map(route_id, new))

    def held_by_map(self, route_id: int, new: list[JunctionRecord]) -> list[JunctionRecord]:
        """The `new` junctions of route `route_id` that the map of the others holds
        (`core.junction_check`; the operator's first, then by confidence); the rest are
        left out and kept in `rejected` (with why) until the next scan of the route."""
        stays = [
            j for j in self.data.tables.junctions()
            if j.source == "operator" or route_id not in (j.route_a, j.route_b)
        ]  # fmt: skip
        trusted = [(as_junction(j), math.inf if j.source == "operator" else j.confidence)
                   for j in stays]  # fmt: skip
        candidates = [(replace(as_junction(j), id=-1 - k), j.confidence) for k, j in enumerate(new)]
        verdicts = check_junctions(self.data.shapes(), trusted + candidates, self.check)
        out = {-1 - c.junction.id for c in verdicts if c.kept and c.junction.id < 0}
        rejected = [c for c in verdicts if not c.kept and c.junction.id < 0]
        for c in rejected:
            j = c.junction
            log.warning(
                "junction route %d at %.1f m = route %d at %.1f m left out: on the map its "
                "ends lie %.1f m apart (at most %.1f m)", j.route_a, j.distance_a_m,
                j.route_b, j.distance_b_m, c.residual_m, c.allowed_m,
            )  # fmt: skip
        with self._lock:  # this scan's verdicts replace the route's last ones
            others = [c for c in self._rejected if not _joins(c.junction, route_id)]
            self._rejected = others + rejected
        return [j for k, j in enumerate(new) if k in out]

    @property
    def rejected(self) -> list[Checked]:
        """Junctions the scans found but the map could not hold (`core.junction_check`),
        since each route's last scan; not those of a route deleted since, nor those the
        operator has joined since (a junction there, in force or removed as wrong)."""
        routes = {r.id for r in self.data.store.routes() if r.complete}
        joined = [  # in force, or joined and then removed by the operator: not left out
            (j.route_a, j.distance_a_m, j.route_b, j.distance_b_m)
            for j in self.data.tables.junctions(removed=True)
        ]
        with self._lock:
            left_out = list(self._rejected)
        return [
            c for c in left_out
            if {c.junction.route_a, c.junction.route_b} <= routes
            and not any(near(_as_match(c.junction), k, self.params.separation_m) for k in joined)
        ]  # fmt: skip

    def _scan_pair(
        self, a_id: int, frames: tuple[TeachFrames, NDArray[np.float64]], b_id: int, b_set: int
    ) -> list[Match]:
        """Junction matches of route A's frames on route B: the samples, then finer samples
        around each stretch found."""
        p = self.params
        _, dist = frames
        route_b, index_b = self.data.loaded(b_set)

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
        pano = self.data.store.teach_image(a_id, int(teach.seq[i]))
        found = localise(
            route_b, pano, self.data.nav_params, index=index_b,
            settings=self.data.localise_params,
        )  # fmt: skip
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


def _as_match(j: Junction) -> Match:
    return Match(j.route_a, j.distance_a_m, j.route_b, j.distance_b_m, j.relative_heading_deg,
                 1.0, 1.0)  # fmt: skip


def _joins(j: Junction, route_id: int) -> bool:
    """Junction `j` has route `route_id` at one of its ends."""
    return route_id in (j.route_a, j.route_b)
