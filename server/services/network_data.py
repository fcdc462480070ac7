"""`NetworkData`: what the network's parts read of the route database (read-only).

The complete routes with their latest reference sets, each route's taught frames with their
distances on the navigator's axis (`metrics.route_distances_m`) and its taught odometry
(`core.network.RouteShape`), and each reference set's `Route` with its coarse localisation
index (`core.global_localisation.RouteIndex`), the last `INDEX_CACHE` kept. Shared by the
junction scans (`junctions.py`) and the places, map and plans (`network.py`).
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np
from numpy.typing import NDArray

from core.global_localisation import LocaliseParams, RouteIndex
from core.network import Junction, RouteShape
from core.params import NavParams
from core.route import Route
from server.services import references as refs
from server.services.errors import Conflict, InvalidRequest, NotFound
from server.services.metrics import route_distances_m
from server.services.routes import _found
from server.store import RouteStore, TeachFrames
from server.store.network import JunctionRecord, NetworkTables

#: Reference sets whose coarse index is kept (each ~12 MB per km of route).
INDEX_CACHE = 8


class NetworkData:
    """The network's view of the route database (see the module docstring; thread-safe).

    Parameters
    ----------
    store:
        The route database.
    nav_params:
        Navigation parameters (the localisation's image parameters).
    localise_params:
        Tuning of the localisation; default its own.
    """

    def __init__(
        self,
        store: RouteStore,
        nav_params: NavParams,
        localise_params: LocaliseParams | None = None,
    ) -> None:
        self.store = store
        self.tables = NetworkTables(store)
        self.nav_params = nav_params
        self.localise_params = localise_params if localise_params is not None else LocaliseParams()
        self._lock = threading.Lock()
        self._indexes: OrderedDict[int, tuple[Route, RouteIndex]] = OrderedDict()

    def complete_length(self, route_id: int) -> float:
        """Route `route_id`'s length (m); `NotFound`, or `Conflict` when it is incomplete."""
        with _found():
            record = self.store.route(route_id)
        if not record.complete:
            raise Conflict(f"route {route_id} is incomplete: teach it again")
        return float(self.frames(route_id)[1][-1])

    def frames(self, route_id: int) -> tuple[TeachFrames, NDArray[np.float64]]:
        """The teaching frames (no images) and their route distances (m)."""
        with _found():
            teach = self.store.teach_frames(route_id, images=False)
        if len(teach) < 2:
            raise InvalidRequest(f"route {route_id} has {len(teach)} frames; at least 2 needed")
        return teach, route_distances_m(teach.wheels)

    def routes_with_references(self) -> list[tuple[int, int]]:
        """(route_id, latest reference set id) of every complete route that has one."""
        out = []
        for record in self.store.routes():
            if record.complete:
                ref = self.store.latest_reference_set(record.id, entries=False)
                if ref is not None:
                    out.append((record.id, ref.id))
        return out

    def loaded(self, set_id: int) -> tuple[Route, RouteIndex]:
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

    def shapes(self) -> dict[int, RouteShape]:
        """The taught odometry of every complete route, by route id."""
        shapes = {}
        for record in self.store.routes():
            if not record.complete:
                continue
            try:
                teach, dist = self.frames(record.id)
            except (NotFound, InvalidRequest):
                continue
            poses = teach.poses.astype(np.float64)
            shapes[record.id] = RouteShape(record.id, record.name, dist, poses)
        return shapes


def as_junction(j: JunctionRecord) -> Junction:
    """A stored junction as the map's `core.network.Junction`."""
    return Junction(
        j.id, j.route_a, j.distance_a_m, j.route_b, j.distance_b_m, j.relative_heading_deg
    )
