"""`server.services.run_start.plan_start`: where and how a run starts, given where the
robot was found (no simulator: `Localisation` values made by hand)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from core.global_localisation import Localisation, LocaliseParams, localise
from core.image import strip_source_cols
from core.lateral_check import LateralCheck
from core.params import NavParams
from core.route import Route
from server.services.errors import Conflict, InvalidRequest, NotAtStart
from server.services.run_start import (
    RouteLocaliser,
    StartPlan,
    plan_start,
    run_end_m,
)
from server.services.runs import completed_reason
from tests.core.synthetic import FeatureWorld, straight_route_panoramas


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
        second_distance_m=9.0, margin=0.3, coarse_peak=0.8, shift_deg=heading_deg,
        parallax_deg=0.5,
    )


ROUTE = _route()


def _plan(found: Localisation, direction: str = "forward", route: Route = ROUTE) -> StartPlan:
    return plan_start(1, route, found, direction, sim=True)  # type: ignore[arg-type]


def test_a_robot_on_the_route_facing_along_it_starts_where_it_is() -> None:
    plan = _plan(_found(7.3, heading_deg=12.0))
    assert (plan.start_m, plan.heading_deg, plan.turn_rad) == (7.3, 12.0, 0.0)


def test_near_the_start_it_starts_at_the_taught_start() -> None:
    assert _plan(_found(0.3)).start_m == 0.0


def test_a_reverse_run_starts_at_the_same_place_on_the_reverse_axis() -> None:
    """Found 7.3 m along a 20 m route facing back along it: a reverse run starts 12.7 m
    along the reverse route with the heading as found; a forward run turns round first."""
    found = _found(7.3, direction="reverse", heading_deg=-5.0)
    back = _plan(found, "reverse")
    assert back.start_m == pytest.approx(ROUTE.length_m - 7.3)
    assert (back.heading_deg, back.turn_rad) == (-5.0, 0.0)
    ahead = _plan(found, "forward")
    assert ahead.start_m == 7.3
    assert ahead.heading_deg == pytest.approx(175.0)
    assert ahead.turn_rad == pytest.approx(math.radians(-175.0))  # back the short way


@pytest.mark.parametrize(
    ("heading_deg", "turn_deg"),
    [(29.0, 0.0), (-29.0, 0.0), (45.0, -45.0), (-45.0, 45.0), (120.0, -120.0)],
)
def test_turned_more_than_30_degrees_it_turns_on_the_spot(
    heading_deg: float, turn_deg: float
) -> None:
    """heading = current - route, counter-clockwise positive (DESIGN): it turns back."""
    plan = _plan(_found(5.0, heading_deg=heading_deg))
    assert plan.start_m == 5.0
    assert math.degrees(plan.turn_rad) == pytest.approx(turn_deg)


def test_facing_back_with_a_10_degree_offset_turns_170_the_short_way() -> None:
    plan = _plan(_found(5.0, direction="reverse", heading_deg=10.0))
    assert math.degrees(plan.turn_rad) == pytest.approx(170.0)  # counter-clockwise


@pytest.mark.parametrize(
    ("found", "direction", "match", "hint"),
    [
        (_found(5.0, on_route=False), "forward", "not on route 1", "Put robot at route start"),
        (_found(19.6), "forward", "at the end of route 1", "the other way"),
        (_found(0.4, direction="reverse"), "reverse", "at the start", "the other way"),
    ],
    ids=["not-on-route", "at-end", "reverse-at-start"],
)
def test_refusals_say_why_and_what_to_do(
    found: Localisation, direction: str, match: str, hint: str
) -> None:
    with pytest.raises(NotAtStart, match=match) as refused:
        _plan(found, direction)
    assert hint in refused.value.hint


def test_at_the_end_of_a_loop_is_at_its_start() -> None:
    loop = _route(loop=True)
    assert _plan(_found(loop.length_m - 0.2), route=loop).start_m == 0.0
    assert _plan(_found(0.2, direction="reverse"), "reverse", route=loop).start_m == 0.0


def test_a_runs_own_end_lies_ahead_the_way_it_goes() -> None:
    assert run_end_m(1, ROUTE, "forward", 5.0, 12.0) == 12.0
    assert run_end_m(1, ROUTE, "reverse", 5.0, 3.0) == pytest.approx(ROUTE.length_m - 3.0)
    with pytest.raises(Conflict, match="not ahead of the robot"):
        run_end_m(1, ROUTE, "forward", 5.0, 5.2)
    with pytest.raises(Conflict, match="behind"):
        run_end_m(1, ROUTE, "reverse", ROUTE.length_m - 12.0, 12.3)
    with pytest.raises(InvalidRequest, match="within route 1"):
        run_end_m(1, ROUTE, "forward", 0.0, ROUTE.length_m + 1.0)
    assert run_end_m(1, ROUTE, "forward", 0.0, ROUTE.length_m + 0.3) == ROUTE.length_m


def test_a_refusal_survives_pickling_with_its_hint() -> None:
    """Evaluation workers send exceptions back through a process pool."""
    import pickle

    refusal = NotAtStart("not on route 1", hint="drive it onto the route")
    back = pickle.loads(pickle.dumps(refusal))
    assert isinstance(back, NotAtStart)
    assert (str(back), back.hint) == ("not on route 1", "drive it onto the route")


def test_a_robot_beside_the_taught_path_is_refused_with_its_side() -> None:
    """Found clearly on the route but with the view behind turned 6 deg against the view
    ahead (`core.lateral_check`): refused, saying which side; within the bound it starts."""
    beside = LateralCheck(parallax_deg=-6.0, max_parallax_deg=4.0)
    with pytest.raises(NotAtStart, match="to the right of the taught path") as refused:
        plan_start(1, ROUTE, _found(7.3), "forward", sim=True, lateral=beside)
    assert "taught path" in (refused.value.hint or "")
    near = LateralCheck(parallax_deg=2.0, max_parallax_deg=4.0)
    assert plan_start(1, ROUTE, _found(7.3), "forward", sim=True, lateral=near).start_m == 7.3
    unknown = LateralCheck(parallax_deg=math.nan, max_parallax_deg=4.0)
    assert plan_start(1, ROUTE, _found(7.3), "reverse", sim=True, lateral=unknown).start_m > 0


def test_a_spread_start_is_carried_to_the_plan() -> None:
    """A start on a stretch (`core.start_stretch`) keeps its spread whichever way the run
    goes; a start on one place has none."""
    spread = replace(_found(7.3), spread_m=1.2)
    assert _plan(spread).start_sigma_m == 1.2
    assert _plan(replace(spread, direction="reverse"), "reverse").start_sigma_m == 1.2
    assert _plan(_found(7.3)).start_sigma_m == 0.0


def _frozen_route() -> tuple[Route, np.ndarray]:
    """The feature world's straight route with the view frozen over 4.2-6.3 m, and that
    view with heavy noise over the frontal template's columns (the view behind clean)."""
    params = NavParams()
    world = FeatureWorld.random(seed=4, length_m=12.0)
    panoramas, d = straight_route_panoramas(world)
    view = world.panorama(5.25, 0.0, 0.0)
    panoramas = panoramas.copy()
    panoramas[12:19] = view
    route = Route.from_panoramas(panoramas, d, params)
    cols = strip_source_cols(route.panorama_width, params.image)
    frame = view.astype(np.float64)
    frame[:, cols] += np.random.default_rng(1).normal(0.0, 35.0, (frame.shape[0], cols.shape[0]))
    return route, np.clip(frame, 0, 255).astype(np.uint8)


def test_the_localiser_starts_a_frame_it_cannot_pin_down_on_its_stretch() -> None:
    """The frontal view is noisy, so one place's peak is below the gate and `localise`
    alone refuses; the stretch of alike references (4.2-6.3 m) with the clean view behind
    admits it: on the route at 5.25 m +/- 1.05 m. A frame noisy all round stays refused."""
    route, frame = _frozen_route()
    params = NavParams()
    alone = localise(route, frame, params)
    assert not alone.on_route and alone.peak < LocaliseParams().min_peak
    found = RouteLocaliser().localise(1, 1, route, frame, params)
    assert found.on_route
    assert found.distance_m == pytest.approx(5.25)
    assert found.spread_m == pytest.approx(1.05)
    assert _plan(found, route=route).start_sigma_m == pytest.approx(1.05)
    noisy = np.clip(
        frame + np.random.default_rng(2).normal(0.0, 130.0, frame.shape), 0, 255
    ).astype(np.uint8)
    refused = RouteLocaliser().localise(1, 1, route, noisy, params)
    assert not refused.on_route and refused.spread_m == 0.0


def test_a_completed_run_says_where_it_ended_on_the_taught_axis() -> None:
    """A reverse run ends at the route's start, not "the end of the route"; a run told
    where to stop says where that is on the route as taught."""
    assert completed_reason("forward", None, 20.0) == "completed: reached the end of the route"
    assert "back at the route's start" in completed_reason("reverse", None, 20.0)
    assert completed_reason("forward", 7.5, 20.0) == "completed: reached 7.5 m along the route"
    assert completed_reason("reverse", 12.5, 20.0) == (
        "completed: reached 7.5 m along the route, driving back"
    )
