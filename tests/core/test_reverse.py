"""Reverse following (`core.reverse`): known answers, its geometry, and a closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.errors import InvalidRoute
from core.navigator import Navigator
from core.params import NavParams
from core.references import ArraySource
from core.reverse import reverse_distance_m, reverse_strips, reversed_from_panoramas, reversed_route
from core.route import Route, strip_width
from tests.core.synthetic import ROUTE_LENGTH_M, FeatureWorld, straight_route_panoramas
from tests.core.test_navigator import _drive


@pytest.fixture(scope="module")
def panoramas(world: FeatureWorld) -> tuple[np.ndarray, np.ndarray]:
    return straight_route_panoramas(world)


def test_the_reverse_templates_are_the_references_seen_half_a_turn_around(
    panoramas: tuple[np.ndarray, np.ndarray],
) -> None:
    """Known answer: the reverse route's strips are those of a forward route taught from
    the same panoramas rolled by W / 2 (a robot facing the other way), in reverse order."""
    pano, d = panoramas
    params = NavParams()
    forward = Route.from_panoramas(pano, d, params)
    reverse = reversed_from_panoramas(forward, pano)
    w = pano.shape[2]
    turned = Route.from_panoramas(np.roll(pano, w // 2, axis=2)[::-1].copy(), d, params)
    assert np.array_equal(reverse.strips, turned.strips)
    assert reverse.rear_strips is not None and turned.rear_strips is not None
    assert np.array_equal(reverse.rear_strips, turned.rear_strips)
    assert not np.array_equal(reverse.strips, forward.strips[::-1])  # it is another view


@settings(max_examples=40, deadline=None)
@given(
    steps=st.lists(st.floats(0.05, 2.0), min_size=2, max_size=30),
    headings=st.lists(st.floats(-math.pi, math.pi), min_size=30, max_size=30),
)
def test_reversing_twice_is_the_identity_and_a_left_turn_becomes_a_right_turn(
    steps: list[float], headings: list[float]
) -> None:
    n = len(steps)
    d = np.cumsum(steps) - steps[0]
    if d[-1] <= 0:
        d[-1] = 1.0
    theta = np.unwrap(np.asarray(headings[:n]))
    strips = np.zeros((n, 4, strip_width(36, 3, 180.0)), np.uint8)
    forward = Route(
        references=ArraySource(strips),
        panorama_width=36,
        patch_px=3,
        template_fov_deg=180.0,
        distances_m=d,
        poses=np.column_stack([np.cos(theta), np.sin(theta), theta]),
        sharp_turn=np.arange(n) % 3 == 0,
        profile_distance_m=d.copy(),
        profile_theta_rad=theta.copy(),
    )
    back = reversed_route(forward, ArraySource(strips))
    length = forward.length_m
    assert back.length_m == pytest.approx(length)
    assert back.distances_m[0] == 0.0 and np.all(np.diff(back.distances_m) >= 0)
    assert np.allclose(back.distances_m, length - d[::-1])
    assert np.array_equal(back.sharp_turn, forward.sharp_turn[::-1])
    assert np.allclose(back.poses[:, :2], forward.poses[::-1, :2])
    again = reversed_route(back, ArraySource(strips))
    assert np.allclose(again.distances_m, forward.distances_m)
    assert np.allclose(again.poses[:, 2], forward.poses[:, 2] + 2 * math.pi)
    assert np.allclose(again.profile_distance_m, forward.profile_distance_m)
    # the taught turn rate changes sign (the turn feed-forward turns the other way)
    for s in np.linspace(0.25, max(length - 0.25, 0.25), 5):
        rate = forward.turn_rate_at(float(s))
        assert back.turn_rate_at(reverse_distance_m(length, float(s))) == pytest.approx(
            -rate, abs=1e-9
        )


def test_strips_that_do_not_fit_the_route_are_refused(
    panoramas: tuple[np.ndarray, np.ndarray],
) -> None:
    pano, d = panoramas
    forward = Route.from_panoramas(pano, d, NavParams())
    with pytest.raises(InvalidRoute, match="strip width"):
        reversed_route(forward, ArraySource(forward.strips[:, :, :-2].copy()))
    with pytest.raises(ValueError, match="one"):
        reversed_from_panoramas(forward, pano[:-1])
    front, rear = reverse_strips(pano, NavParams().image, 0.0)
    assert rear is None and front.shape == forward.strips.shape


def test_a_reverse_run_drives_the_route_back_to_its_start(
    world: FeatureWorld, panoramas: tuple[np.ndarray, np.ndarray]
) -> None:
    """Closed loop on the procedural world: the robot starts at the route's end facing
    back along it, 0.3 m to the side and turned 8 deg, and follows the reverse route to
    the start, localised all the way."""
    pano, d = panoramas
    forward = Route.from_panoramas(pano, d, NavParams())
    reverse = reversed_from_panoramas(forward, pano)
    nav = Navigator(reverse, NavParams())
    log = _drive(
        nav, world, nav.initial_state(0.0, theta_delta_rad=math.radians(8.0)),
        x0=ROUTE_LENGTH_M, y0=0.3, th0=math.pi + math.radians(8.0), steps=80,
    )
    x, y, _, last = log[-1]
    assert last.at_end
    assert x < 0.6  # back at the start of the forward route
    assert abs(y) < 0.12  # converged onto the taught line
    # the belief follows the truth: reverse distance = L - x
    errors = [abs(out.diagnostics.distance_m - (ROUTE_LENGTH_M - xi)) for xi, _, _, out in log]
    assert max(errors[10:]) < 0.25
    assert all(out.localisation_ok for *_, out in log[5:])
