"""The simulated world: routes, clear start, surfaces and slip, sonar ranges, determinism."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from server.sim.world import SURFACES, World, build_world, list_worlds, point_segment_distances


@pytest.fixture(scope="module")
def campus() -> World:
    return build_world("campus", seed=0)


@pytest.fixture(scope="module")
def plaza() -> World:
    return build_world("plaza", seed=0)


def test_named_worlds_and_unknown_name() -> None:
    assert {"campus", "plaza"} <= set(list_worlds())
    with pytest.raises(ValueError, match="campus"):
        build_world("atlantis")


@pytest.mark.parametrize(("name", "length"), [("short", 50.0), ("medium", 322.0), ("long", 732.0)])
def test_route_lengths_match_the_paper(campus: World, name: str, length: float) -> None:
    route = campus.routes[name]
    assert route.length_m == pytest.approx(length, rel=0.02)
    # every route turns sharply at least once (90 deg corners)
    assert np.max(np.abs(route.turn_angles_deg())) >= 60.0


def test_short_route_starts_at_origin_heading_plus_x_with_20m_clear(campus: World) -> None:
    route = campus.routes["short"]
    start = route.start_pose
    assert (start.x_m, start.y_m, start.theta_rad) == (0.0, 0.0, 0.0)
    for dy in (-0.5, 0.0, 0.5):
        assert campus.range_at(0.0, dy, 0.0, 30.0) >= 20.0
    for x in np.arange(0.0, 20.01, 0.5):
        assert campus.surface_at(float(x), 0.0).name == "path"
        assert campus.clearance_m(float(x), 0.0) >= 1.0


@pytest.mark.parametrize("name", ["short", "medium", "long"])
def test_routes_keep_clear_of_walls_and_obstacles(campus: World, name: str) -> None:
    pts = campus.routes[name].waypoints
    for a, b in itertools.pairwise(pts):
        for s in np.linspace(0.0, 1.0, int(np.hypot(*(b - a))) + 1):
            q = a + s * (b - a)
            assert point_segment_distances(q, campus.walls.a, campus.walls.b).min() >= 1.5
            gap = np.hypot(*(campus.billboards.pos - q).T) - campus.billboards.radius
            assert gap.min() >= 1.4


def test_surfaces_and_slip_lookup(campus: World) -> None:
    slip = {s.name: s.slip for s in SURFACES}
    assert slip["path"] == 0.0 and slip["grass"] > slip["gravel"] > slip["path"]
    assert campus.surface_at(5.0, 0.0).name == "path"  # the mall
    assert campus.surface_at(5.0, -10.0).name == "grass"  # the open lawn
    assert campus.surface_at(140.0, -20.0).name == "gravel"  # gravel path south
    assert campus.surface_at(100.0, 10.0).name == "paving"  # the square
    assert campus.surface_at(1e4, 1e4).name == "grass"  # beyond the raster
    assert campus.surface_at(140.0, -20.0).slip == pytest.approx(0.03)
    # deterministic in position, and the vectorised form agrees
    xs = np.array([5.0, 5.0, 140.0, 100.0])
    ys = np.array([0.0, -10.0, -20.0, 10.0])
    codes = campus.surface_codes(xs, ys)
    assert [SURFACES[c].name for c in codes] == ["path", "grass", "gravel", "paving"]
    with pytest.raises(ValueError):
        campus.surface_at(math.nan, 0.0)


def test_range_at_known_wall(plaza: World) -> None:
    # building B1 of the plaza: footprint x 0..24, y 5..22; its south face is y = 5
    assert plaza.range_at(2.0, 0.0, math.pi / 2, 50.0) == pytest.approx(5.0, abs=1e-9)
    assert plaza.range_at(2.0, 0.0, math.pi / 2, 3.0) == 3.0  # capped at max range
    # looking back along the path there is nothing for 12 m
    assert plaza.range_at(0.0, 0.0, math.pi, 12.0) == 12.0
    with pytest.raises(ValueError):
        plaza.range_at(0.0, 0.0, 0.0, 0.0)


def test_same_seed_same_world_other_seed_differs() -> None:
    a, b, c = build_world("plaza", 3), build_world("plaza", 3), build_world("plaza", 4)
    assert np.array_equal(a.walls.height, b.walls.height)
    assert np.array_equal(a.billboards.pos, b.billboards.pos)
    assert np.array_equal(a.ground, b.ground)
    assert not np.array_equal(a.billboards.pos[:5], c.billboards.pos[:5])
    assert a.routes["short"].length_m == c.routes["short"].length_m  # layout fixed per name


def test_route_point_at_interpolates_along_the_polyline(campus: World) -> None:
    r = campus.routes["short"]
    p = r.point_at(40.0)
    assert (p.x_m, p.y_m) == pytest.approx((30.0, 10.0))
    assert p.theta_rad == pytest.approx(math.pi / 2)
    assert r.point_at(-5.0).x_m == 0.0 and r.point_at(1e3).y_m == pytest.approx(20.0)


PAPER_ROUTES = {"campus": ("short", "medium", "long"), "plaza": ("short",)}


@pytest.mark.parametrize("world_name", ["campus", "plaza"])
def test_network_routes_lie_on_the_paper_routes_corridors(world_name: str) -> None:
    """The routes added for the network (issue 16) follow the corridors of the paper's
    routes, so they clear no scenery of their own (the world renders as before), and each
    meets another one at its start or end (a junction)."""
    world = build_world(world_name, seed=0)
    paper = [world.routes[n].waypoints for n in PAPER_ROUTES[world_name]]
    extra = [n for n in world.routes if n not in PAPER_ROUTES[world_name]]
    assert len(extra) >= 3
    for name in extra:
        pts = world.routes[name].waypoints
        for a, b in itertools.pairwise(pts):
            for s in np.linspace(0.0, 1.0, 25):
                q = a + s * (b - a)
                off = min(
                    point_segment_distances(q, p[:-1], p[1:]).min() for p in paper
                )
                assert off < 1e-9, (name, q)
        ends = [world.routes[o].waypoints[[0, -1]] for o in extra if o != name]
        mine = pts[[0, -1]]
        assert any(np.min(np.hypot(*(e[:, None] - mine[None]).T)) < 1e-9 for e in ends), name
