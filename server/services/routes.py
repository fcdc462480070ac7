"""`RouteCatalog`: the taught routes and their reference sets, as the console sees them.

Create happens in teaching (`TeachController`); here are read, rename, delete, thumbnails,
paths and reference selection. A route in use (being taught or repeated) cannot be deleted
or re-selected. Store "not found" errors become the services' `NotFound` in one place
(`_found`).

`load` gives the navigator's `core.route.Route` of a reference set, its strips read from the
store by window (`server.services.references.load_route`: memory flat with route length).
The last one loaded is kept (and the last reverse one, `core.reverse`), so a run, the
localisation before it and the live view share one route and one strip cache (a reference
set never changes once stored).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator

import numpy as np
from numpy.typing import NDArray

from core.adaptive_selection import SelectionMode
from core.global_localisation import Direction
from core.params import NavParams
from core.route import Route
from server.services import references as refs
from server.services.activity import Activity
from server.services.errors import Conflict, InvalidRequest, NotFound
from server.services.models import ReferenceSummary, RouteInfo
from server.services.params import ServiceParams
from server.store import RecordNotFound, RouteDeletion, RouteStore
from server.store.db import RouteRecord
from server.store.images import encode_image


@contextlib.contextmanager
def _found() -> Iterator[None]:
    """Translate the store's `RecordNotFound` into `NotFound` (HTTP 404)."""
    try:
        yield
    except RecordNotFound as error:
        raise NotFound(str(error)) from error


class RouteCatalog:
    """Routes in the store (see the module docstring)."""

    def __init__(
        self,
        store: RouteStore,
        activity: Activity,
        nav_params: NavParams,
        params: ServiceParams,
        *,
        on_references: Callable[[int], None] | None = None,
    ) -> None:
        self.store = store
        self._on_references = on_references
        self._activity = activity
        self.nav_params = nav_params
        self.params = params
        self._loaded_lock = threading.Lock()
        self._loaded: dict[Direction, tuple[int, Route]] = {}  # the last set, each way

    def load(self, reference_set_id: int, direction: Direction = "forward") -> Route:
        """The navigator's route of reference set `reference_set_id` (see the module
        docstring; `NotFound` if there is none), or its reverse (`core.reverse`)."""
        with self._loaded_lock:
            loaded = self._loaded.get(direction)
        if loaded is not None and loaded[0] == reference_set_id:
            return loaded[1]
        route = refs.load_route(self.store, reference_set_id, direction=direction)
        with self._loaded_lock:
            self._loaded[direction] = (reference_set_id, route)
        return route

    def record(self, route_id: int) -> RouteRecord:
        """The stored route (`NotFound` if there is none)."""
        with _found():
            return self.store.route(route_id)

    def list_routes(self) -> list[RouteInfo]:
        return [self.info(r.id) for r in self.store.routes()]

    def info(self, route_id: int) -> RouteInfo:
        rec = self.record(route_id)
        ref = self.store.latest_reference_set(route_id, entries=False)
        return RouteInfo(
            id=rec.id,
            name=rec.name,
            created_unix_s=rec.created_unix_s,
            complete=rec.complete,
            frames=rec.frames,
            length_m=rec.length_m,
            reference_set_id=None if ref is None else ref.id,
            reference_count=None if ref is None else ref.count,
            reference_bytes=None if ref is None else ref.bytes,
            world=rec.world,
        )

    def path(self, route_id: int) -> NDArray[np.float64]:
        """The taught odometry path, `(N, 3)` x_m, y_m, theta_rad (for display)."""
        with _found():
            return self.store.teach_frames(route_id, images=False).poses

    def truth_path(self, route_id: int) -> NDArray[np.float64]:
        """Simulator only: the taught true path `(N, 3)` (NaN rows on real hardware)."""
        with _found():
            return self.store.teach_frames(route_id, images=False).truth

    def rename(self, route_id: int, name: str) -> RouteInfo:
        with _found():
            try:
                self.store.rename_route(route_id, name)
            except ValueError as error:
                raise InvalidRequest(str(error)) from error
        return self.info(route_id)

    def delete(self, route_id: int) -> RouteDeletion:
        """Delete a route with its frames, reference sets, runs, places and junctions;
        returns which places, junctions and missions went with it. `Conflict` if in use."""
        activity = self._activity
        with activity.lock:
            if activity.teach is not None and activity.teach.route_id == route_id:
                raise Conflict("the route is being taught")
            if activity.run is not None and activity.run.route_id == route_id:
                raise Conflict("the route is being repeated")
            if route_id in activity.deleting:
                raise Conflict("the route is already being deleted")
            activity.deleting.add(route_id)  # no run starts on it meanwhile
        try:  # the store work, outside the lock (a large route takes a while)
            with self._loaded_lock:
                self._loaded.clear()  # its reference sets go with it
            with _found():
                return self.store.delete_route(route_id)
        finally:
            with activity.lock:
                activity.deleting.discard(route_id)

    def thumbnail(self, route_id: int) -> bytes:
        """A PNG of the route's first panorama."""
        with _found():
            self.store.route(route_id)
            return encode_image(self.store.teach_image(route_id, 0), "png")

    def select_references(
        self,
        route_id: int,
        max_separation_m: float | None = None,
        max_rotation_deg: float | None = None,
        sharp_turn_threshold: float | None = None,
        *,
        mode: SelectionMode = "fixed",
    ) -> ReferenceSummary:
        """Run the core's reference selection on the stored teaching frames; store the set.

        `sharp_turn_threshold` is the curvature threshold in deg of heading per metre
        (`core.params.SelectionParams.sharp_turn_deg_per_m`); None keeps the default.
        `mode` "adaptive": where the view changed (`server.services.references`).
        """
        activity = self._activity
        with activity.lock:
            if activity.teach is not None and activity.teach.route_id == route_id:
                raise Conflict("the route is still being taught")
        sel = refs.selection_params(
            self.nav_params.selection, max_separation_m, max_rotation_deg, sharp_turn_threshold
        )
        summary = refs.select_and_store(
            self.store, route_id, self.nav_params, sel, codec=self.params.reference_codec,
            mode=mode,
        )  # fmt: skip
        if self._on_references is not None:  # e.g. a junction scan of the network
            self._on_references(route_id)
        return summary

    def references_for_run(self, route_id: int) -> tuple[int, str | None]:
        """The id of the reference set a run uses (the newest; selected with the defaults if
        there is none) and the notice that says so (None when it existed)."""
        ref = self.store.latest_reference_set(route_id, entries=False)
        if ref is not None:
            return ref.id, None
        ref_id = self.select_references(route_id).reference_set_id
        sel = self.nav_params.selection
        return ref_id, (
            "the route had no references: selected them with the defaults "
            f"({sel.max_separation_m:g} m, {sel.max_rotation_deg:g} deg)"
        )
