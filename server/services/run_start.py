"""The checks before a run moves: is the robot at the route's start?

- `require_not_at_teach_end`: the odometry tells for sure when the robot has not moved since
  teaching ended (same odometry frame, same process): it is still at the route's end. Cheap,
  so it runs first (before any reference selection).
- `require_camera_at_start`: the panorama against the route's references
  (`core.start_check`).

Each raises `NotAtStart` with a hint the console shows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.params import NavParams
from core.route import Route
from core.start_check import StartCheck, check_start
from server.services.errors import NotAtStart

#: A robot within this distance (m, odometry) of where teaching ended has not left the end.
STILL_AT_END_M = 0.5
#: Routes shorter than this (m) may start and end in the same place: the end test is moot.
END_TEST_MIN_M = 2 * STILL_AT_END_M


@dataclass(frozen=True, slots=True)
class TeachEnd:
    """Where teaching of `route_id` ended, in the odometry frame it was taught in (m)."""

    route_id: int
    x_m: float
    y_m: float
    length_m: float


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
    if teach_end is None or teach_end.route_id != route_id or teach_end.length_m < END_TEST_MIN_M:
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
    """The start check's result when the camera sees the route's start; else `NotAtStart`."""
    check = check_start(route, panorama, params)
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
