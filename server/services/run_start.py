"""The checks before a run moves: where on the route is the robot, and may it start there?

- `require_not_at_teach_end`: the odometry tells for sure when the robot has not moved since
  teaching ended (same odometry frame, same process): it is still at the route's end. Cheap,
  so it runs first (before any reference selection).
- `RouteLocaliser` + `plan_start`: the panorama localised along the whole route
  (`core.global_localisation`; not in the paper, whose repeat starts where teaching
  started). A run starts wherever the robot is found on the route, forward or in reverse
  (`core.reverse`); facing the other way, or turned more than `MAX_START_HEADING_DEG` from
  the way it is to go, it turns on the spot first (`core.turn_in_place`). Not on the route,
  or at the end it would drive to, it is refused.
- `require_camera_at_start`: the older rule (the robot must stand at the start,
  `core.start_check`); runs no longer use it.

Each raises `NotAtStart` with a hint the console shows.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.global_localisation import (
    Direction,
    Localisation,
    LocaliseParams,
    RouteIndex,
    wrap_deg,
)
from core.lateral_check import LateralCheck
from core.params import NavParams
from core.reverse import reverse_distance_m
from core.route import Route
from core.start_check import StartCheck, check_start
from core.start_stretch import StretchParams, localise_on_stretch
from core.turn_in_place import turn_for
from server.services.errors import Conflict, InvalidRequest, NotAtStart

#: A robot within this distance (m, odometry) of where teaching ended has not left the end.
STILL_AT_END_M = 0.5
#: Routes shorter than this (m) may start and end in the same place: the end test is moot.
END_TEST_MIN_M = 2 * STILL_AT_END_M
#: A robot found turned more than this (deg) from the way it is to go turns on the spot first.
MAX_START_HEADING_DEG = 30.0
#: A robot found within this distance (m) of the route's end is "at the end" (no run).
AT_END_M = 1.0
#: A robot found within this distance (m) of the start starts at 0: the taught start (one
#: reference spacing is 0.35 m by default), as every run did before localisation.
START_SNAP_M = 0.5
#: First and last taught positions closer than this (m): the route is a loop.
LOOP_GAP_M = 2 * STILL_AT_END_M


@dataclass(frozen=True, slots=True)
class TeachEnd:
    """Where teaching of `route_id` started and ended, in the odometry frame it was taught
    in (m)."""

    route_id: int
    x_m: float
    y_m: float
    length_m: float
    start_x_m: float
    start_y_m: float

    @property
    def is_loop(self) -> bool:
        """The route ends where it started: standing at its end is standing at its start."""
        gap_m = math.hypot(self.x_m - self.start_x_m, self.y_m - self.start_y_m)
        return gap_m <= 2 * STILL_AT_END_M


def _hint(sim: bool) -> str:
    move = (
        "Use \u201cPut robot at route start\u201d or drive it there by hand"
        if sim
        else "Drive it there by hand"
    )
    return f"{move}: where teaching began, facing the way it set off; then start the run."


def require_not_at_teach_end(
    route_id: int, odometry_xy: tuple[float, float], teach_end: TeachEnd | None, *, sim: bool
) -> None:
    """Raise `NotAtStart` when the robot still stands where teaching of `route_id` ended."""
    if (
        teach_end is None
        or teach_end.route_id != route_id
        or teach_end.length_m < END_TEST_MIN_M
        or teach_end.is_loop
    ):
        return
    moved = math.hypot(odometry_xy[0] - teach_end.x_m, odometry_xy[1] - teach_end.y_m)
    if moved <= STILL_AT_END_M:
        raise NotAtStart(
            f"not at the start of route {route_id}: the robot is still where teaching ended, "
            f"{teach_end.length_m:.1f} m along the route",
            hint=_hint(sim),
        )


def require_camera_at_start(
    route_id: int, route: Route, panorama: NDArray[np.uint8], params: NavParams, *, sim: bool
) -> StartCheck:
    """The start check's result when the camera sees the route's start; else `NotAtStart`
    (or `Conflict` when the route was taught with another camera geometry)."""
    try:
        check = check_start(route, panorama, params)
    except ValueError as error:
        raise Conflict(
            f"route {route_id} cannot be checked against this camera: {error} (the camera "
            "file changed since the route was taught: teach it again)"
        ) from error
    if check.at_start:
        return check
    if check.facing_backwards:
        where = (
            "the robot faces the wrong way (the camera image turned by 180\u00b0 matches the "
            f"start: score {check.reversed_peak:.2f} against {check.start_peak:.2f})"
        )
    elif math.isfinite(check.elsewhere_distance_m) and check.elsewhere_peak > check.start_peak:
        where = (
            f"the camera image matches {check.elsewhere_distance_m:.1f} m along the route "
            f"(score {check.elsewhere_peak:.2f}) better than its start "
            f"(score {check.start_peak:.2f})"
        )
    else:
        where = (
            f"the camera image does not match the route's start clearly enough (score "
            f"{check.start_peak:.2f}; at least {check.min_peak:.2f} and clearly above "
            f"elsewhere on the route, {check.elsewhere_peak:.2f})"
        )
    raise NotAtStart(f"not at the start of route {route_id}: {where}", hint=_hint(sim))


# --------------------------------------------------------------------- localisation
class RouteLocaliser:
    """Localises panoramas along routes, keeping the coarse index of the last reference set
    (`core.global_localisation.RouteIndex`, ~12 MB per km) for the next query on it."""

    def __init__(
        self, settings: LocaliseParams | None = None, stretch: StretchParams | None = None
    ) -> None:
        self.settings = settings if settings is not None else LocaliseParams()
        self.stretch = stretch if stretch is not None else StretchParams()
        self._lock = threading.Lock()
        self._cached: tuple[int, RouteIndex] | None = None

    def localise(
        self,
        route_id: int,
        reference_set_id: int,
        route: Route,
        panorama: NDArray[np.uint8],
        params: NavParams,
    ) -> Localisation:
        """Where `panorama` is on `route` (`Conflict` when the camera geometry differs)."""
        with self._lock:
            cached = self._cached
        try:
            same = cached is not None and cached[0] == reference_set_id
            if cached is not None and same and cached[1].params.image == params.image:
                # a reference set never changes: its route as loaded before is this one
                index = cached[1]
            else:
                index = RouteIndex(route, params, self.settings)
            found = localise_on_stretch(
                index.route, panorama, params, index=index, settings=self.settings,
                stretch=self.stretch,
            )  # fmt: skip
        except ValueError as error:
            raise Conflict(
                f"route {route_id} cannot be localised with this camera: {error} (the camera "
                "file changed since the route was taught: teach it again)"
            ) from error
        with self._lock:
            self._cached = (reference_set_id, index)
        return found


def is_loop(route: Route) -> bool:
    """The route ends where it started (taught odometry)."""
    gap = float(np.hypot(*(route.poses[-1, :2] - route.poses[0, :2])))
    return gap <= LOOP_GAP_M and route.length_m >= END_TEST_MIN_M


def _move_hint(sim: bool, what: str) -> str:
    move = (
        f"Use \u201cPut robot at route start\u201d or {what} by hand"
        if sim
        else f"{what[0].upper()}{what[1:]} by hand"
    )
    return f"{move}; then start the run."


def not_on_route_hint(sim: bool) -> str:
    return _move_hint(sim, "drive it onto the route")


@dataclass(frozen=True, slots=True)
class StartPlan:
    """How a run sets off from where the robot was found.

    Attributes
    ----------
    direction : the way the run follows the route.
    start_m : where the run starts, along the route the way it is followed (m: for a
        reverse run from the route's end, `core.reverse.reverse_distance_m`).
    heading_deg : the robot's heading relative to that way, before any turn (deg, CCW +).
    turn_rad : the turn on the spot before setting off (rad, CCW +; 0 for none): the
        heading back onto the route when it is more than `MAX_START_HEADING_DEG` off.
    start_sigma_m : the spread of the run's initial belief around `start_m` (m; 0: all on
        one place; `core.start_stretch` for a start one frame could not pin down).
    """

    direction: Direction
    start_m: float
    heading_deg: float
    turn_rad: float
    start_sigma_m: float = 0.0


def plan_start(
    route_id: int,
    route: Route,
    found: Localisation,
    direction: Direction,
    *,
    sim: bool,
    lateral: LateralCheck | None = None,
) -> StartPlan:
    """Where and how a run in `direction` starts from where `found` put the robot; else
    `NotAtStart` with a hint: not on the route, beside it (`lateral`, `core.lateral_check`),
    or at the end it would drive to (a loop's end is its start: distance 0). A robot facing
    the other way, or turned more than `MAX_START_HEADING_DEG`, turns on the spot first
    (`core.turn_in_place`)."""
    length = route.length_m
    if not found.on_route:
        d = found.distance_m
        where = (
            f"the camera image matches no place on it clearly enough (best {found.peak:.2f} "
            f"at {d:.1f} m"
            + (
                f", {found.second_peak:.2f} at {found.second_distance_m:.1f} m"
                if math.isfinite(found.second_distance_m)
                else ""
            )
            + ")"
        )
        raise NotAtStart(f"not on route {route_id}: {where}", hint=not_on_route_hint(sim))
    if lateral is not None and lateral.beside:
        raise NotAtStart(
            f"beside route {route_id}: found at {found.distance_m:.1f} m, but standing to "
            f"the {lateral.side} of the taught path (seen against it, the view behind turns "
            f"{abs(lateral.parallax_deg):.1f}\u00b0 from the view ahead; on the path at most "
            f"{lateral.max_parallax_deg:.0f}\u00b0, about 1 m off)",
            hint=_move_hint(sim, "drive it onto the taught path"),
        )
    same_way = found.direction == direction
    heading = found.heading_deg if same_way else wrap_deg(found.heading_deg + 180.0)
    d = found.distance_m if direction == "forward" else reverse_distance_m(length, found.distance_m)
    turn = turn_for(heading, MAX_START_HEADING_DEG)
    if d <= START_SNAP_M:
        d = 0.0
    elif d >= length - AT_END_M:
        if not is_loop(route):
            end = "end" if direction == "forward" else "start (where a reverse run ends)"
            raise NotAtStart(
                f"the robot is at the {end} of route {route_id}: found at "
                f"{found.distance_m:.1f} m of {length:.1f} m",
                hint=_move_hint(sim, "drive it back to where the run should start")
                + " Or follow the route the other way.",
            )
        d = 0.0
    return StartPlan(
        direction=direction, start_m=d, heading_deg=heading, turn_rad=turn,
        start_sigma_m=found.spread_m,
    )  # fmt: skip


#: A run's own end (`to_m`) must lie at least this far (m) ahead of where it starts.
MIN_RUN_M = 0.5
#: A `to_m` this little (m) beyond the route's last reference is its end.
END_SNAP_M = 0.5


def run_end_m(
    route_id: int, route: Route, direction: Direction, start_m: float, to_m: float
) -> float:
    """Where a run that is to stop at `to_m` (m along the route as taught) ends along its
    own route (the reverse route's axis for a reverse run); `InvalidRequest` outside the
    route (up to `END_SNAP_M` past its end is its end), `Conflict` when it does not lie at
    least `MIN_RUN_M` ahead of `start_m`."""
    length = route.length_m
    if length < to_m <= length + END_SNAP_M:
        to_m = length  # the route's end as taught (its last frame may be no reference)
    if not (math.isfinite(to_m) and 0.0 <= to_m <= length):
        raise InvalidRequest(
            f"to_m must be within route {route_id}'s 0..{length:.1f} m, got {to_m}"
        )
    end = to_m if direction == "forward" else reverse_distance_m(length, to_m)
    if end < start_m + MIN_RUN_M:
        ahead = "ahead of" if direction == "forward" else "behind (towards the start of)"
        raise Conflict(
            f"the run would end at {to_m:.1f} m, which is not {ahead} the robot on route "
            f"{route_id} by {MIN_RUN_M} m: it stands at "
            f"{start_m if direction == 'forward' else reverse_distance_m(length, start_m):.1f} m"
        )
    return end
