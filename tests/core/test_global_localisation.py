"""`core.global_localisation` on the synthetic feature world's straight 12 m route."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.global_localisation import LocaliseParams, RouteIndex, localise, top_rows, wrap_deg
from core.params import ImageParams, NavParams
from core.route import Route
from tests.core.synthetic import FeatureWorld, straight_route_panoramas

PARAMS = NavParams()


@pytest.fixture(scope="module")
def panoramas(world: FeatureWorld) -> tuple[np.ndarray, np.ndarray]:
    return straight_route_panoramas(world)


@pytest.fixture(scope="module")
def index(route: Route) -> RouteIndex:
    return RouteIndex(route, PARAMS)


def test_each_reference_is_found_at_its_own_distance_facing_forward(
    route: Route, panoramas: tuple[np.ndarray, np.ndarray], index: RouteIndex
) -> None:
    """Known answer: a reference's own panorama lies at its distance, heading 0."""
    panos, d = panoramas
    errors, headings = [], []
    for pano, distance in zip(panos, d, strict=True):
        found = localise(route, pano, PARAMS, index=index)
        assert found.on_route and found.direction == "forward", found
        assert found.peak == pytest.approx(1.0, abs=0.02)
        errors.append(found.distance_m - distance)
        headings.append(found.heading_deg)
    print(f"\nmax |distance error| {np.max(np.abs(errors)):.3f} m, "
          f"max |heading| {np.max(np.abs(headings)):.4f} deg")
    assert np.max(np.abs(errors)) <= 0.1  # within a third of the 0.35 m spacing
    assert np.max(np.abs(headings)) < 0.05


def test_each_reference_turned_by_180_is_found_in_reverse(
    route: Route, panoramas: tuple[np.ndarray, np.ndarray], index: RouteIndex
) -> None:
    panos, d = panoramas
    w = panos.shape[2]
    for pano, distance in zip(panos[::3], d[::3], strict=True):
        found = localise(route, np.roll(pano, w // 2, axis=1), PARAMS, index=index)
        assert found.on_route and found.direction == "reverse", found
        assert found.distance_m == pytest.approx(distance, abs=0.1)
        assert abs(found.heading_deg) < 0.05


@pytest.mark.parametrize("roll_px", [-60, -25, 7, 40, 100])
def test_a_turned_reference_gives_its_turn_as_heading(
    route: Route, panoramas: tuple[np.ndarray, np.ndarray], index: RouteIndex, roll_px: int
) -> None:
    """Rolled by +k columns = turned counter-clockwise by k deg (`shift_deg`'s sign)."""
    panos, d = panoramas
    found = localise(route, np.roll(panos[17], roll_px, axis=1), PARAMS, index=index)
    turn = wrap_deg(roll_px * 360 / panos.shape[2])
    assert found.distance_m == pytest.approx(d[17], abs=0.1)
    assert found.direction == ("forward" if abs(turn) <= 90 else "reverse")
    # relative to the direction found: turned 100 deg = facing back, turned -80 deg from it
    expected = turn if found.direction == "forward" else wrap_deg(turn - 180.0)
    assert found.heading_deg == pytest.approx(expected, abs=0.1)


def test_between_references_and_a_little_off_the_route(
    world: FeatureWorld, route: Route, index: RouteIndex
) -> None:
    found = localise(route, world.panorama(5.2, 0.3, math.radians(15.0)), PARAMS, index=index)
    assert found.on_route and found.direction == "forward", found
    assert found.distance_m == pytest.approx(5.2, abs=0.35)
    assert found.heading_deg == pytest.approx(15.0, abs=3.0)
    assert found.margin > 0.2 and found.second_distance_m >= 0


def test_a_panorama_from_elsewhere_is_not_on_the_route(route: Route, index: RouteIndex) -> None:
    """Other worlds: their panoramas match no place of this route clearly. Unrelated places
    score up to ~0.46 in this synthetic world (its features are all alike; 0.33-0.36 in the
    simulator's campus, which the default `min_peak` 0.40 is set for), its own places ~1:
    the world's threshold is 0.5."""
    strict = LocaliseParams(min_peak=0.5)
    for seed in (11, 12, 13):
        other = FeatureWorld.random(seed=seed, length_m=12.0)
        for x, theta in ((2.0, 0.0), (6.0, 1.0), (10.0, 3.0)):
            found = localise(route, other.panorama(x, 0.0, theta), PARAMS, settings=strict)
            assert not found.on_route, found
            assert found.peak < 0.5 and found.margin < 0.2


def test_without_an_index_it_builds_one_and_answers_the_same(
    route: Route, panoramas: tuple[np.ndarray, np.ndarray], index: RouteIndex
) -> None:
    a = localise(route, panoramas[0][20], PARAMS)
    b = localise(route, panoramas[0][20], PARAMS, index=index)
    assert a == b


def test_bad_inputs_are_refused(route: Route) -> None:
    with pytest.raises(ValueError, match="panorama of shape"):
        localise(route, np.zeros((10, 10), np.uint8), PARAMS)
    with pytest.raises(ValueError, match="uint8"):
        localise(route, np.zeros((route.panorama_height, route.panorama_width)), PARAMS)
    with pytest.raises(ValueError, match="n_candidates"):
        LocaliseParams(n_candidates=0)


@settings(max_examples=25, deadline=None)
@given(
    ref=st.integers(min_value=0, max_value=34),
    roll_px=st.integers(min_value=-179, max_value=180),
)
def test_property_a_rolled_reference_is_found_where_it_was_taught(
    route: Route, panoramas: tuple[np.ndarray, np.ndarray], index: RouteIndex,
    ref: int, roll_px: int,
) -> None:
    """Any reference turned by any whole number of columns: found at its distance, the
    direction and heading of the turn (at exactly 90 deg, forward +90 and reverse -90 are
    the same pose: either is right)."""
    panos, d = panoramas
    found = localise(route, np.roll(panos[ref], roll_px, axis=1), PARAMS, index=index)
    turn = wrap_deg(roll_px * 360 / panos.shape[2])
    assert found.on_route
    assert found.distance_m == pytest.approx(d[ref], abs=0.1)
    if abs(turn) != 90:
        assert found.direction == ("forward" if abs(turn) < 90 else "reverse")
    expected = turn if found.direction == "forward" else wrap_deg(turn - 180.0)
    assert abs(wrap_deg(found.heading_deg - expected)) < 0.1


@given(st.floats(min_value=-1e4, max_value=1e4, allow_nan=False))
def test_property_wrap_deg_lands_in_half_open_range(angle: float) -> None:
    w = wrap_deg(angle)
    assert -180.0 < w <= 180.0
    assert math.isclose(math.cos(math.radians(w)), math.cos(math.radians(angle)), abs_tol=1e-6)


@pytest.fixture(scope="module")
def out_and_back(world: FeatureWorld) -> tuple[Route, float]:
    """8 m out along y = 0 heading +x, a half turn, 8 m back along y = 0.3 heading -x;
    returns the route and where the return leg starts (m along the route)."""
    out = np.arange(0.0, 8.0 + 1e-9, 0.35)
    turn = np.linspace(0.0, math.pi, 6)[1:-1]
    r = 0.15
    poses = [(x, 0.0, 0.0) for x in out]
    poses += [(8.0 + r * math.sin(a), r - r * math.cos(a), a) for a in turn]
    back = [(x, 2 * r, math.pi) for x in out[::-1]]
    poses += back
    xy = np.array([(x, y) for x, y, _ in poses])
    d = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    panos = np.stack([world.panorama(x, y, th) for x, y, th in poses])
    theta = np.array([th for _, _, th in poses])
    route = Route.from_panoramas(panos, d, PARAMS, theta_rad=theta)
    return route, float(d[len(out) + len(turn)])


@pytest.mark.parametrize("facing", ["out", "back"])
def test_on_an_out_and_back_route_the_leg_the_robot_faces_along_wins(
    world: FeatureWorld, out_and_back: tuple[Route, float], facing: str
) -> None:
    """Between the two legs at x = 4 m the robot sees one place, forward on one leg and
    backward on the other: it is found on the leg it faces along, forward."""
    route, back_start = out_and_back
    theta = 0.0 if facing == "out" else math.pi
    found = localise(route, world.panorama(4.0, 0.15, theta), PARAMS)
    assert found.direction == "forward", found
    expected = 4.0 if facing == "out" else back_start + 4.0
    assert found.distance_m == pytest.approx(expected, abs=0.5), found
    assert abs(found.heading_deg) < 5.0, found


def test_the_rows_that_count_stay_within_the_templates_rows(
    route: Route, panoramas: tuple[np.ndarray, np.ndarray]
) -> None:
    """`rows_fraction = 1` asks for every row, but 50-row frontal templates keep 50 of 70:
    the coarse index and the fine match use those 50, and a reference is still found."""
    every = LocaliseParams(rows_fraction=1.0)
    fifty = ImageParams(template_rows=50)
    assert top_rows(70, every, fifty) == slice(0, 50)
    assert top_rows(70, every, ImageParams()) == slice(0, 70)  # the default: every row
    assert top_rows(70, LocaliseParams(), fifty) == slice(0, 34)  # the default half
    params = replace(PARAMS, image=fifty)
    panos, d = panoramas
    cut = Route.from_panoramas(panos, d, params)
    found = localise(cut, panos[12], params, settings=every)
    assert found.on_route and found.distance_m == pytest.approx(d[12], abs=0.1)
