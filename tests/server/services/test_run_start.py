"""`server.services.run_start.require_startable`: where a run may start, given where the
robot was found (no simulator: `Localisation` values made by hand)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.global_localisation import Localisation
from core.params import NavParams
from core.route import Route
from server.services.errors import NotAtStart
from server.services.run_start import require_startable


def _route(loop: bool = False) -> Route:
    d = np.arange(0.0, 20.0 + 1e-9, 0.5)
    theta = d / (20.0 / (2 * math.pi)) if loop else None
    panos = np.random.default_rng(0).integers(0, 256, (d.shape[0], 70, 360), dtype=np.uint8)
    return Route.from_panoramas(panos, d, NavParams(), theta_rad=theta)


def _found(distance_m: float, *, direction: str = "forward", heading_deg: float = 0.0,
           on_route: bool = True) -> Localisation:
    return Localisation(
        on_route=on_route, distance_m=distance_m, direction=direction,  # type: ignore[arg-type]
        heading_deg=heading_deg, peak=0.8, index=0, second_peak=0.5,
        second_distance_m=9.0, margin=0.3, coarse_peak=0.8,
    )


ROUTE = _route()


def test_a_robot_on_the_route_facing_along_it_starts_where_it_is() -> None:
    assert require_startable(1, ROUTE, _found(7.3, heading_deg=12.0), sim=True) == 7.3


def test_near_the_start_it_starts_at_the_taught_start() -> None:
    assert require_startable(1, ROUTE, _found(0.3), sim=False) == 0.0


@pytest.mark.parametrize(
    ("found", "match", "hint"),
    [
        (_found(5.0, on_route=False), "not on route 1", "Put robot at route start"),
        (_found(5.0, direction="reverse"), "faces the wrong way", "Turn the robot"),
        # heading = current - route, counter-clockwise positive (DESIGN): turn back the other way
        (_found(5.0, heading_deg=-45.0), "turned -45", "45\u00b0 counter-clockwise"),
        (_found(5.0, heading_deg=45.0), r"turned \+45", "45\u00b0 clockwise"),
        (_found(19.6), "at the end of route 1", "Put robot at route start"),
    ],
    ids=["not-on-route", "reverse", "turned-right", "turned-left", "at-end"],
)
def test_refusals_say_why_and_what_to_do(found: Localisation, match: str, hint: str) -> None:
    with pytest.raises(NotAtStart, match=match) as refused:
        require_startable(1, ROUTE, found, sim=True)
    assert hint in refused.value.hint


def test_turning_hints_name_the_way_to_turn() -> None:
    with pytest.raises(NotAtStart) as left:
        require_startable(1, ROUTE, _found(5.0, heading_deg=40.0), sim=False)
    assert "40\u00b0 clockwise" in left.value.hint and "Put robot" not in left.value.hint
    with pytest.raises(NotAtStart) as back:  # facing back, 10 deg CCW of it: turn 170 CCW
        require_startable(1, ROUTE, _found(5.0, direction="reverse", heading_deg=10.0),
                          sim=False)
    assert "170\u00b0 counter-clockwise" in back.value.hint


def test_at_the_end_of_a_loop_is_at_its_start() -> None:
    loop = _route(loop=True)
    assert require_startable(1, loop, _found(loop.length_m - 0.2), sim=True) == 0.0
