"""Shared fixtures of the core tests: the synthetic feature world and its straight route."""

from __future__ import annotations

import pytest

from core.params import NavParams
from core.route import Route
from tests.core.synthetic import ROUTE_LENGTH_M, FeatureWorld, straight_route_panoramas


@pytest.fixture(scope="module")
def world() -> FeatureWorld:
    """300 random vertical features around a 12 m straight route (seed 4)."""
    return FeatureWorld.random(seed=4, length_m=ROUTE_LENGTH_M)


@pytest.fixture(scope="module")
def route(world: FeatureWorld) -> Route:
    """References every 35 cm along y = 0, default parameters (rear strips included)."""
    return Route.from_panoramas(*straight_route_panoramas(world), NavParams())
