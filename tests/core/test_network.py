"""`core.network`: the map of routes, places and junctions, and shortest plans over it.

Known answers on a T of two straight routes; `hypothesis` invariants on random networks.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.network import (
    Junction,
    Leg,
    NoPath,
    Place,
    RouteShape,
    build_network,
    path_between,
    plan_path,
)

PENALTY = 10.0


def straight(route_id: int, length_m: float, theta_rad: float = 0.0) -> RouteShape:
    """A straight route from its odometry origin, heading `theta_rad` (odometry frame)."""
    d = np.linspace(0.0, length_m, max(int(length_m) + 1, 2))
    poses = np.stack(
        [d * math.cos(theta_rad), d * math.sin(theta_rad), np.full_like(d, theta_rad)], 1
    )
    return RouteShape(route_id, f"r{route_id}", d, poses)


#: Route 1 runs 100 m east; route 2 starts 50 m along it and runs 40 m north (taught with its
#: own odometry, which starts at 0 heading east: a -90 deg relative heading at the junction).
T_ROUTES = [straight(1, 100.0), straight(2, 40.0)]
T_JUNCTION = Junction(7, 1, 50.0, 2, 0.0, relative_heading_deg=-90.0)


def t_network(places: list[Place] | None = None):  # type: ignore[no-untyped-def]
    return build_network(T_ROUTES, places or [], [T_JUNCTION])


def test_positions_chain_the_taught_odometry_through_the_junction() -> None:
    net = t_network([Place(3, "bench", 2, 30.0)])
    by_id = {n.id: n for n in net.nodes}
    assert (by_id["route:2:end"].x_m, by_id["route:2:end"].y_m) == pytest.approx((50.0, 40.0))
    assert (by_id["place:3"].x_m, by_id["place:3"].y_m) == pytest.approx((50.0, 30.0))
    assert (by_id["junction:7"].x_m, by_id["junction:7"].y_m) == pytest.approx((50.0, 0.0))
    assert {n.group for n in net.nodes} == {1}
    assert net.world_path(2)[-1] == pytest.approx([50.0, 40.0])


def test_edges_are_the_segments_between_consecutive_nodes() -> None:
    net = t_network([Place(3, "bench", 2, 30.0)])
    got = sorted((e.route_id, e.from_id, e.to_id, e.length_m) for e in net.edges)
    assert got == [
        (1, "junction:7", "route:1:end", 50.0),
        (1, "route:1:start", "junction:7", 50.0),
        (2, "junction:7", "place:3", 30.0),
        (2, "place:3", "route:2:end", 10.0),
        (2, "route:2:start", "junction:7", 0.0),  # route 2 starts at the junction
    ]


def test_a_plan_turns_onto_the_other_route_at_the_junction() -> None:
    plan = plan_path(t_network(), (1, 10.0), (2, 30.0), facing="forward", turn_penalty_m=PENALTY)
    assert plan.legs == (Leg(1, 10.0, 50.0, "forward", 0.0), Leg(2, 0.0, 30.0, "forward", 90.0))
    assert plan.length_m == plan.cost_m == 70.0 and plan.turnarounds == 0
    assert "junction:7" in plan.via


def test_back_the_other_way_both_legs_are_reverse_and_it_turns_right() -> None:
    plan = plan_path(t_network(), (2, 30.0), (1, 10.0), facing="reverse", turn_penalty_m=PENALTY)
    assert plan.legs == (Leg(2, 30.0, 0.0, "reverse", 0.0), Leg(1, 50.0, 10.0, "reverse", -90.0))
    assert plan.cost_m == 70.0


def test_facing_the_wrong_way_costs_a_turn_around_at_the_start() -> None:
    plan = plan_path(t_network(), (1, 10.0), (1, 30.0), facing="reverse", turn_penalty_m=PENALTY)
    assert plan.legs == (Leg(1, 10.0, 30.0, "forward", 180.0),)
    assert plan.turnarounds == 1 and plan.cost_m == 20.0 + PENALTY


def test_an_unjoined_route_has_no_path_and_its_own_group() -> None:
    net = build_network([*T_ROUTES, straight(5, 20.0)], [], [T_JUNCTION])
    assert {n.group for n in net.nodes if n.stops[0][0] == 5} == {5}
    with pytest.raises(NoPath, match="not joined"):
        plan_path(net, (1, 0.0), (5, 10.0))
    with pytest.raises(ValueError, match="not in the network"):
        plan_path(net, (9, 0.0), (5, 10.0))


def test_a_turn_around_is_cheaper_than_a_long_detour_only_below_its_penalty() -> None:
    # at 50 m on route 1 facing east, a goal at 45 m: turn around (penalty) and drive 5 m
    plan = plan_path(t_network(), (1, 50.0), (1, 45.0), facing="forward", turn_penalty_m=3.0)
    assert plan.legs == (Leg(1, 50.0, 45.0, "reverse", 180.0),) and plan.cost_m == 8.0


# ---------------------------------------------------------------------------- properties
@st.composite
def networks(draw: st.DrawFn):  # type: ignore[no-untyped-def]
    """Straight routes taught in one odometry frame, each heading one of eight ways, and
    junctions between them anywhere (their relative headings agree with the routes')."""
    n = draw(st.integers(1, 4))
    headings = [draw(st.sampled_from(range(-135, 181, 45))) for _ in range(n)]
    routes = [
        straight(i + 1, draw(st.floats(5.0, 60.0)), math.radians(h)) for i, h in enumerate(headings)
    ]
    junctions = []
    for k in range(draw(st.integers(0, 5)) if n > 1 else 0):
        a, b = draw(st.lists(st.integers(1, n), min_size=2, max_size=2, unique=True))
        junctions.append(Junction(
            k + 1, a, draw(st.floats(0.0, routes[a - 1].length_m)),
            b, draw(st.floats(0.0, routes[b - 1].length_m)),
            float(headings[a - 1] - headings[b - 1]),
        ))  # fmt: skip
    return routes, junctions


def _where(draw: st.DrawFn, routes: list[RouteShape]) -> tuple[int, float]:
    r = draw(st.sampled_from(routes))
    return r.route_id, draw(st.floats(0.0, r.length_m))


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_plans_add_up_chain_and_never_lose_to_staying_on_the_route(data: st.DataObject) -> None:
    routes, junctions = data.draw(networks())
    net = build_network(routes, [], junctions)
    start, goal = _where(data.draw, routes), _where(data.draw, routes)
    facing = data.draw(st.sampled_from(["forward", "reverse", None]))
    try:
        plan = plan_path(net, start, goal, facing=facing, turn_penalty_m=PENALTY)
    except NoPath:
        assert start[0] != goal[0]
        return
    assert plan.length_m == pytest.approx(sum(g.length_m for g in plan.legs))
    assert plan.cost_m == pytest.approx(plan.length_m + PENALTY * plan.turnarounds)
    for g in plan.legs:
        assert g.length_m > 0 and (g.to_m > g.from_m) == (g.direction == "forward")
    joins = {(j.route_a, j.distance_a_m, j.route_b, j.distance_b_m) for j in junctions}
    joins |= {(b, db, a, da) for a, da, b, db in joins}

    def same_place(p: tuple[int, float], q: tuple[int, float]) -> bool:
        """Equal, or joined by junctions (at one distance on the routes between)."""
        seen, todo = {p}, [p]
        while todo:
            r, d = todo.pop()
            if (r, d) == pytest.approx(q):
                return True
            for a, da, b, db in joins:
                if a == r and da == pytest.approx(d) and (b, db) not in seen:
                    seen.add((b, db))
                    todo.append((b, db))
        return False

    if plan.legs:
        assert same_place((plan.legs[0].route_id, plan.legs[0].from_m), start)
        assert same_place((plan.legs[-1].route_id, plan.legs[-1].to_m), goal)
    for g, h in itertools.pairwise(plan.legs):
        assert same_place((g.route_id, g.to_m), (h.route_id, h.from_m))
    if start[0] == goal[0]:
        wrong_way = facing is not None and (facing == "forward") != (goal[1] >= start[1])
        direct = abs(goal[1] - start[1]) + (PENALTY if wrong_way and goal[1] != start[1] else 0)
        assert plan.cost_m <= direct + 1e-9


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_costs_are_symmetric_when_the_facing_is_free(data: st.DataObject) -> None:
    routes, junctions = data.draw(networks())
    net = build_network(routes, [], junctions)
    a, b = _where(data.draw, routes), _where(data.draw, routes)
    try:
        there = plan_path(net, a, b, turn_penalty_m=PENALTY).cost_m
    except NoPath:
        with pytest.raises(NoPath):
            plan_path(net, b, a, turn_penalty_m=PENALTY)
        return
    assert plan_path(net, b, a, turn_penalty_m=PENALTY).cost_m == pytest.approx(there)


def test_junctions_that_put_one_place_twice_on_a_route_give_two_legs_not_one() -> None:
    """Found by the property test above: r1 at 0 and at 3 m are both r2's start, so a plan
    may leave r1 at 0 and join it again at 3; the legs then say so, and add up."""
    routes = [straight(1, 5.0, math.radians(-135)), straight(2, 5.0, math.radians(-135))]
    junctions = [
        Junction(1, 1, 3.0, 2, 0.0, 0.0),
        Junction(2, 1, 0.0, 2, 0.0, 0.0),
    ]
    net = build_network(routes, [], junctions)
    plan = plan_path(net, (1, 1.0), (1, 2.0), facing="reverse", turn_penalty_m=PENALTY)
    assert plan.length_m == pytest.approx(sum(g.length_m for g in plan.legs))
    assert plan.cost_m == pytest.approx(plan.length_m + PENALTY * plan.turnarounds)


def test_a_run_distance_maps_onto_the_chained_map() -> None:
    """Route 2 at 30 m is 30 m north of the junction 50 m along route 1 (known answer)."""
    net = t_network()
    assert net.point_at(2, 30.0) == pytest.approx((50.0, 30.0))
    assert net.point_at(1, 12.5) == pytest.approx((12.5, 0.0))
    assert net.point_at(2, 99.0) == pytest.approx((50.0, 40.0))  # clamped to the end


def test_a_leg_path_runs_between_its_distances_in_the_order_of_travel() -> None:
    net = t_network()
    forward = net.leg_path(1, 47.5, 50.0)
    assert np.allclose(forward, [[47.5, 0.0], [48.0, 0.0], [49.0, 0.0], [50.0, 0.0]])
    back = net.leg_path(2, 30.0, 0.0)  # reverse: from 30 m back to the junction
    assert back[0] == pytest.approx([50.0, 30.0]) and back[-1] == pytest.approx([50.0, 0.0])
    assert np.all(np.diff(back[:, 1]) < 0) and len(back) == 31
    assert path_between(np.array([0.0, 1.0]), np.array([[0, 0], [1, 0]]), 2.0, 5.0).tolist() == [
        [1.0, 0.0],
        [1.0, 0.0],
    ]  # beyond the end: both ends clamped onto it
