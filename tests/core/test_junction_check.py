"""`core.junction_check`: junctions held to the map the others make, on straight and
turning routes each taught in its own odometry frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.junction_check import JunctionCheckParams, _inverse, check_junctions
from core.network import Junction, RouteShape, Transform2D


def _shape(route_id: int, world: list[tuple[float, float]], frame: Transform2D) -> RouteShape:
    """A route through the world points `world` (m), its odometry in `frame` (the
    transform from the world into the route's own odometry frame)."""
    pts = np.array(world, np.float64)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    d = np.concatenate([[0.0], np.cumsum(seg)])
    fine = np.linspace(0.0, d[-1], int(d[-1] / 0.25) + 1)
    x, y = np.interp(fine, d, pts[:, 0]), np.interp(fine, d, pts[:, 1])
    heading = np.unwrap(np.arctan2(np.gradient(y), np.gradient(x)))
    odo = np.array([frame.apply(float(a), float(b)) for a, b in zip(x, y, strict=True)])
    return RouteShape(
        route_id, f"r{route_id}", fine, np.column_stack([odo, heading + frame.phi_rad])
    )


#: Three routes: 1 east along y = 0 (0-100 m), 2 north from 1's end (100, 0)-(100, 60),
#: 3 from (0, 60) east to 2's end (100, 60): a square's three sides.
WORLD = {
    1: [(0.0, 0.0), (100.0, 0.0)],
    2: [(100.0, 0.0), (100.0, 60.0)],
    3: [(0.0, 60.0), (100.0, 60.0)],
}


def _routes(frames: dict[int, Transform2D]) -> dict[int, RouteShape]:
    return {r: _shape(r, WORLD[r], frames[r]) for r in WORLD}


TRUE = [
    (Junction(1, 1, 100.0, 2, 0.0, -90.0), 0.6),
    (Junction(2, 2, 60.0, 3, 100.0, 90.0), 0.5),
]
#: 3 at 30 m is (30, 60); 1 at 30 m is (30, 0): alike, 60 m apart.
WRONG = (Junction(3, 3, 30.0, 1, 30.0, 0.0), 0.3)


def test_a_junction_between_far_apart_places_is_rejected() -> None:
    """Known answer: with the two true junctions taken, the wrong one's ends lie 60 m apart
    on the map (the side of the square), more than the 2 m + 5 % of the 190 m path
    (1 at 30 m -> 100 m -> 2 -> 60 m -> 3 back to 30 m) allowed."""
    frames = {1: Transform2D(), 2: Transform2D(0.7, 5.0, -3.0), 3: Transform2D(-2.0, 40.0, 9.0)}
    checked = check_junctions(_routes(frames), [*TRUE, WRONG])
    by_id = {c.junction.id: c for c in checked}
    assert by_id[1].kept and by_id[2].kept
    wrong = by_id[3]
    assert not wrong.kept
    assert wrong.residual_m == pytest.approx(60.0, abs=0.1)
    assert wrong.allowed_m == pytest.approx(2.0 + 0.05 * (70.0 + 60.0 + 70.0), abs=0.1)


def test_the_most_trusted_junctions_make_the_map() -> None:
    """Given more trust than a true one, the wrong junction makes the map and the true one
    that closes the cycle is the one rejected: the caller's order decides (the operator's
    junctions first)."""
    frames = {r: Transform2D() for r in WORLD}
    wrong = (WRONG[0], 0.9)
    checked = {c.junction.id: c for c in check_junctions(_routes(frames), [*TRUE, wrong])}
    assert checked[3].kept and checked[1].kept
    assert not checked[2].kept


def test_junctions_on_unknown_routes_are_kept_unchecked() -> None:
    routes = _routes({r: Transform2D() for r in WORLD})
    stray = (Junction(9, 1, 5.0, 42, 0.0, 0.0), 0.9)
    (only,) = check_junctions(routes, [stray])
    assert only.kept and only.allowed_m == math.inf


#: The square closed: route 4 down its west side, (0, 60) to (0, 0).
SQUARE = {**WORLD, 4: [(0.0, 60.0), (0.0, 0.0)]}
AROUND = [*TRUE, (Junction(5, 3, 0.0, 4, 0.0, 90.0), 0.4)]


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-math.pi, math.pi), st.floats(-500, 500), st.floats(-500, 500)),
        min_size=4,
        max_size=4,
    ),
    st.floats(0.0, 1.9),
)
def test_property_true_junctions_hold_in_any_odometry_frames(
    frames: list[tuple[float, float, float]], error_m: float
) -> None:
    """Whatever frame each route was taught in, the junction that closes the square (4's
    end is 1's start) is kept with an along-route error under the 2 m base, and rejected
    30 m off (more than 2 m + 5 % of the 320 m way round)."""
    routes = {r: _shape(r, SQUARE[r], Transform2D(*f)) for r, f in zip(SQUARE, frames, strict=True)}
    close = Junction(6, 4, 60.0 - error_m, 1, 0.0, -90.0)
    held = check_junctions(routes, [*AROUND, (close, 0.1)])
    assert all(c.kept for c in held), held
    assert held[-1].residual_m == pytest.approx(error_m, abs=0.05)
    far = Junction(6, 4, 30.0, 1, 0.0, -90.0)
    assert not check_junctions(routes, [*AROUND, (far, 0.1)])[-1].kept


def test_the_inverse_undoes_a_transform() -> None:
    t = Transform2D(1.1, 3.0, -7.0)
    back = t.then(_inverse(t))
    assert (back.phi_rad, back.tx_m, back.ty_m) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    x, y = _inverse(t).apply(*t.apply(2.0, 5.0))
    assert (x, y) == pytest.approx((2.0, 5.0))


def test_params_are_checked() -> None:
    for name in ("base_m", "per_m"):
        with pytest.raises(ValueError, match=name):
            JunctionCheckParams(**{name: -1.0})
