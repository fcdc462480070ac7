"""`core.start_check` on the synthetic feature world's straight 12 m route."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.params import NavParams
from core.route import Route
from core.start_check import check_start, reference_peaks
from tests.core.synthetic import FeatureWorld

PARAMS = NavParams()


@pytest.mark.parametrize("x_m", [0.0, 0.1, 0.3])
def test_at_the_start_and_a_little_along_it_is_the_start(
    world: FeatureWorld, route: Route, x_m: float
) -> None:
    check = check_start(route, world.panorama(x_m, 0.0, 0.0), PARAMS)
    assert check.at_start, check
    assert check.start_peak > check.elsewhere_peak and not check.facing_backwards


def test_a_small_offset_and_turn_still_count_as_the_start(
    world: FeatureWorld, route: Route
) -> None:
    check = check_start(route, world.panorama(0.0, 0.2, math.radians(10.0)), PARAMS)
    assert check.at_start, check


@pytest.mark.parametrize("x_m", [4.0, 7.7, 12.0])
def test_further_along_the_route_it_is_not(
    world: FeatureWorld, route: Route, x_m: float
) -> None:
    check = check_start(route, world.panorama(x_m, 0.0, 0.0), PARAMS)
    assert not check.at_start, check
    assert abs(check.elsewhere_distance_m - x_m) <= 1.0  # it says where it looks like


def test_facing_backwards_at_the_start_is_caught(world: FeatureWorld, route: Route) -> None:
    check = check_start(route, world.panorama(0.0, 0.0, math.pi), PARAMS)
    assert not check.at_start and check.facing_backwards, check


def test_an_identical_panorama_scores_its_reference_at_about_one(
    world: FeatureWorld, route: Route
) -> None:
    """Known answer: the peak of a reference's own panorama against it is its self-match."""
    peaks = reference_peaks(route, world.panorama(0.0, 0.0, 0.0), PARAMS, np.array([0, 10]))
    assert peaks[0] == pytest.approx(1.0, abs=0.02)
    assert peaks[1] < peaks[0]


def test_a_panorama_of_the_wrong_size_is_refused(route: Route) -> None:
    with pytest.raises(ValueError, match="panorama of shape"):
        check_start(route, np.zeros((10, 10), np.uint8), PARAMS)
