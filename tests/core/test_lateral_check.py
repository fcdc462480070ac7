"""`core.lateral_check` on the synthetic feature world's straight 12 m route: the robot
localised on the route and then checked for standing beside it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.global_localisation import Localisation, RouteIndex, localise
from core.lateral_check import MAX_PARALLAX_DEG, LateralCheck, check_lateral
from core.params import NavParams, ParallaxParams
from core.route import Route
from tests.core.synthetic import FeatureWorld, straight_route_panoramas

PARAMS = NavParams()


@pytest.fixture(scope="module")
def index(route: Route) -> RouteIndex:
    return RouteIndex(route, PARAMS)


def _check(
    world: FeatureWorld, route: Route, index: RouteIndex, x: float, y: float, theta: float = 0.0
) -> tuple[Localisation, LateralCheck]:
    found = localise(route, world.panorama(x, y, math.radians(theta)), PARAMS, index=index)
    return found, check_lateral(found)


@pytest.mark.parametrize("theta_deg", [0.0, 20.0, 180.0])
def test_on_the_path_the_views_ahead_and_behind_agree(
    world: FeatureWorld, route: Route, index: RouteIndex, theta_deg: float
) -> None:
    """At a reference's own place, facing along the route, turned or facing back: the
    front and rear shifts agree (parallax ~0) and the robot is not beside the path."""
    for x in (2.1, 5.6, 9.1):
        found, lateral = _check(world, route, index, x, 0.0, theta_deg)
        assert found.on_route, found
        assert abs(lateral.parallax_deg) < 0.3, (x, theta_deg, lateral)
        assert not lateral.beside


@pytest.mark.parametrize("theta_deg", [0.0, 180.0])
def test_metres_beside_the_path_is_seen_with_its_side(
    world: FeatureWorld, route: Route, index: RouteIndex, theta_deg: float
) -> None:
    """2 m to the left (+y, facing +x along the route) the rear turns against the front
    by more than the bound, with a positive sign; to the right, negative. Facing back
    along the route changes neither (the side is the path's, facing along it)."""
    for y, side in ((2.0, "left"), (-2.0, "right")):
        found, lateral = _check(world, route, index, 6.0, y, theta_deg)
        assert lateral.beside, (y, theta_deg, found, lateral)
        assert lateral.side == side
        assert lateral.parallax_deg == pytest.approx(math.copysign(abs(lateral.parallax_deg), y))


@settings(max_examples=25, deadline=None)
@given(y=st.floats(0.05, 0.6), x=st.floats(1.0, 10.0))
def test_property_the_parallax_grows_with_the_offset_and_keeps_its_sign(
    world: FeatureWorld, route: Route, index: RouteIndex, y: float, x: float
) -> None:
    """Anywhere along the route, twice as far to one side gives a parallax of the same
    sign and larger, and the mirror side gives the opposite sign."""
    near = _check(world, route, index, x, y)[1].parallax_deg
    far = _check(world, route, index, x, 2 * y)[1].parallax_deg
    mirror = _check(world, route, index, x, -y)[1].parallax_deg
    assert near > 0 and far > near, (near, far)
    assert mirror < 0


def test_a_route_without_rear_strips_cannot_tell(world: FeatureWorld) -> None:
    """Without rear strips localisation measures no parallax, and the check cannot tell."""
    params = NavParams(parallax=ParallaxParams(rear_fov_deg=0.0))
    route = Route.from_panoramas(*straight_route_panoramas(world), params)
    found = localise(route, world.panorama(6.0, 3.0, 0.0), params)
    lateral = check_lateral(found)
    assert math.isnan(found.parallax_deg)
    assert math.isnan(lateral.parallax_deg) and not lateral.beside
    assert lateral.max_parallax_deg == MAX_PARALLAX_DEG


def test_the_bound_is_the_callers(world: FeatureWorld, route: Route, index: RouteIndex) -> None:
    found = _check(world, route, index, 6.0, 0.4)[0]
    p = found.parallax_deg
    assert np.isfinite(p) and p > 0
    assert check_lateral(found, max_parallax_deg=p / 2).beside
    assert not check_lateral(found, max_parallax_deg=p * 2).beside
