"""The network on the simulator, through the real stack: two routes taught on the campus
that cross at right angles; the scans find one junction, where they cross.

Its own module (not `test_network_sim`'s): a module-scoped runtime at 50x stays alive, its
idle lockstep loop rendering as fast as the core allows, until its module ends, so this
pair is taught with no other runtime running beside it, and on either xdist worker."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from tests.server.services.test_network_sim import Net, truth_at, two_routes

pytestmark = pytest.mark.slow


#: Two routes that cross at right angles where the green corridor crosses the mall, each
#: 12 m on either side of the crossing (a right angle needs no more to be told apart).
C_POINTS = [(-39.0, -12.0), (-39.0, 12.0)]
D_POINTS = [(-51.0, 0.0), (-27.0, 0.0)]


@pytest.fixture(scope="module")
def crossing(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Net]:
    yield from two_routes(tmp_path_factory.mktemp("crossing"), C_POINTS, D_POINTS)


def test_a_crossing_is_one_junction_where_the_routes_cross(crossing: Net) -> None:
    rt = crossing.runtime
    junctions = rt.junctions.in_force()
    print("\ncrossing junctions:", junctions)
    assert len(junctions) == 1
    (j,) = junctions
    pa, pb = truth_at(rt, j.route_a, j.distance_a_m), truth_at(rt, j.route_b, j.distance_b_m)
    assert math.hypot(*(pa[:2] - pb[:2])) < 0.5, j
    rel = math.degrees(pa[2] - pb[2])
    assert abs((j.relative_heading_deg - rel + 180) % 360 - 180) < 10.0, j
    assert abs(abs(j.relative_heading_deg) - 90.0) < 10.0
