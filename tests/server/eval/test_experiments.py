"""The experiment matrices match the paper's section V and pair both methods."""

from __future__ import annotations

import pytest

from server.eval.experiments import (
    ADAPTIVE_SUFFIX,
    EXPERIENCE_ROUTE,
    HARD_CASES,
    KEPT_CONDITIONS,
    METHODS,
    NETWORK,
    NETWORK_ROUTES,
    NO_DISTURBANCE,
    TABLE_I,
    TABLE_II,
    Condition,
    Disturbance,
    Experiment,
    OdometryCorruption,
    full_matrix,
    is_experience_route,
    kept_runs,
    pair_by_name,
    quick_matrix,
    resolve_condition,
    route_terrain,
    routes_needed,
    terrain_route,
    world_route,
)


def test_table_i_has_the_papers_23_conditions() -> None:
    assert len(TABLE_I) == 23
    assert TABLE_I[0].name == "09:14-sunny"
    assert TABLE_I[3].name == "10:20-partly-sunny"
    assert TABLE_I[-1].name == "17:57-dusk"
    assert sum(c.sky == "overcast" for c in TABLE_I) == 3
    assert sum(c.sky == "dusk" for c in TABLE_I) == 3


def test_table_ii_has_9_conditions() -> None:
    assert [c.time for c in TABLE_II][:3] == ["16:20", "16:46", "11:20"]
    assert len(TABLE_II) == 9
    assert TABLE_II[3].weather == "Sunny"


def test_full_matrix_groups_and_sizes() -> None:
    items = full_matrix()
    by_group: dict[str, int] = {}
    for e in items:
        by_group[e.group] = by_group.get(e.group, 0) + 1
    assert by_group == {
        "lighting": 46,
        "ground_truth": 18,
        "occlusion": 4,
        "long": 14,
        "indoor": 14,  # the lab route under the long route's 7 conditions, both methods
        "odometry": 12,
        "network": 62,  # 9 reverse + 10 start-anywhere + 4 missions x 3, both methods
        "experiences": 26,  # 6 hard cases x (the teaching alone, + 2 experiences) and one
        # with a run kept under it, both methods
        "selection": 18,  # 3 routes x (fixed, adaptive) x 3 lights, ZK only
    }
    assert len({e.key for e in items}) == len(items)
    assert routes_needed(items) == (
        "medium", "long", "lab", NETWORK, EXPERIENCE_ROUTE, EXPERIENCE_ROUTE + "-brighter-4ev",
        "short", "short" + ADAPTIVE_SUFFIX, "medium" + ADAPTIVE_SUFFIX, "lab" + ADAPTIVE_SUFFIX,
    )  # fmt: skip
    assert all(e.route == "long" for e in items if e.group == "long")
    exp = [e for e in items if e.group == "experiences"]
    assert {e.experiences for e in exp} == {1, 2, 3} and {e.world_route for e in exp} == {"short"}


@pytest.mark.parametrize("items", [quick_matrix(), full_matrix()])
def test_every_experiment_runs_with_both_methods_on_the_same_setup(
    items: tuple[Experiment, ...],
) -> None:
    for name, pair in pair_by_name(items).items():
        if name.startswith("selection/"):  # the selection group compares ZK's references
            assert set(pair) == {"zk"}, name
            continue
        assert set(pair) == set(METHODS), name
        zk, mat = pair["zk"], pair["matsumoto"]
        assert (zk.route, zk.condition, zk.occluders, zk.corruption) == (
            mat.route,
            mat.condition,
            mat.occluders,
            mat.corruption,
        )
        assert (zk.direction, zk.start_m, zk.mission) == (mat.direction, mat.start_m, mat.mission)


def test_the_selection_group_pairs_each_fixed_run_with_an_adaptive_one() -> None:
    items = [e for e in full_matrix() if e.group == "selection"]
    fixed = {e.name.replace("-fixed-", "-"): e for e in items if "-fixed-" in e.name}
    adaptive = {e.name.replace("-adaptive-", "-"): e for e in items if "-adaptive-" in e.name}
    assert fixed.keys() == adaptive.keys() and len(fixed) == 9
    for key, f in fixed.items():
        a = adaptive[key]
        assert a.route == f.route + ADAPTIVE_SUFFIX and a.world_route == f.route
        assert (a.condition, a.waypoint_spacing_m) == (f.condition, f.waypoint_spacing_m)
    assert world_route("medium" + ADAPTIVE_SUFFIX) == "medium"
    assert world_route(EXPERIENCE_ROUTE) == "short"
    assert world_route(EXPERIENCE_ROUTE + "-brighter-4ev") == "short"


def test_experience_routes_name_the_runs_they_keep() -> None:
    assert kept_runs(EXPERIENCE_ROUTE) == tuple((c, NO_DISTURBANCE) for c in KEPT_CONDITIONS)
    bright = {slug: (c, d) for slug, c, d in HARD_CASES}["brighter-4ev"]
    assert kept_runs(EXPERIENCE_ROUTE + "-brighter-4ev") == (bright,)
    assert bright[1].exposure_stops == 4.0
    with pytest.raises(ValueError, match="no hard case"):
        kept_runs(EXPERIENCE_ROUTE + "-nonsense")
    for route in ("short", "short+experiencesX", "short+experiences-", "short" + ADAPTIVE_SUFFIX):
        assert not is_experience_route(route)
        assert world_route(route) == route.removesuffix(ADAPTIVE_SUFFIX)
        with pytest.raises(ValueError, match="not a route with"):
            kept_runs(route)
    on_terrain = terrain_route(EXPERIENCE_ROUTE + "-brighter-4ev", 2.0)
    assert is_experience_route(on_terrain) and kept_runs(on_terrain) == (bright,)
    assert world_route(on_terrain) == "short" and route_terrain(on_terrain) == 2.0
    self_kept = [e for e in full_matrix() if e.name.endswith("-self-e2")]
    assert {(e.name, e.route, e.experiences) for e in self_kept} == {
        ("experiences/brighter-4ev-self-e2", EXPERIENCE_ROUTE + "-brighter-4ev", 2)
    } and {e.method for e in self_kept} == {"zk", "matsumoto"}
    with pytest.raises(ValueError, match="runs with experiences need"):
        Experiment("experiences", "x", "short", bright[0], "zk", experiences=2)


def test_a_run_is_not_kept_under_a_start_offset_or_a_speed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from server.eval import experiments

    noon = Condition("12:46", "sunny")
    monkeypatch.setattr(experiments, "HARD_CASES", (
        ("offset", noon, Disturbance(start_offset_m=0.5)),
        ("fast", noon, Disturbance(speed_mps=1.2)),
    ))  # fmt: skip
    for slug in ("offset", "fast"):
        with pytest.raises(ValueError, match="not kept under a start offset or speed"):
            kept_runs(f"{EXPERIENCE_ROUTE}-{slug}")


def test_the_network_group_runs_back_under_table_ii_and_starts_at_ten_places() -> None:
    items = [
        e for e in full_matrix() if e.group == "network" and e.method == "zk" and not e.mission
    ]
    reverse = [e for e in items if e.direction == "reverse"]
    assert [e.condition for e in reverse] == list(TABLE_II)
    assert all(e.start_m is None for e in reverse)  # from where teaching ended
    starts = sorted(e.start_m for e in items if e.direction == "forward")  # type: ignore[type-var]
    assert len(starts) == 10 and 0 < starts[0] < starts[-1] < 322.0 - 20.0
    with pytest.raises(ValueError, match="direction"):
        Experiment("network", "n", "medium", TABLE_II[0], "zk", direction="up")  # type: ignore[arg-type]


def test_the_network_group_sends_missions_over_every_route_under_three_conditions() -> None:
    items = [e for e in full_matrix() if e.mission is not None]
    assert len(items) == 24 and all(e.group == "network" and e.route == NETWORK for e in items)
    by_mission: dict[str, list[Experiment]] = {}
    for e in items:
        assert e.mission is not None
        by_mission.setdefault(e.mission.slug, []).append(e)
    assert len(by_mission) >= 3
    used: set[str] = set()
    reverse = []
    for slug, runs in by_mission.items():
        mission = runs[0].mission
        assert mission is not None
        legs = mission.expected
        assert len(legs) >= 2, slug  # at least one junction hand-over
        assert legs[0][0] == mission.start_route and legs[-1][0] == mission.goal_route
        used |= {route for route, _ in legs}
        if any(direction == "reverse" for _, direction in legs):
            reverse.append(slug)
        skies = {e.condition.sky for e in runs}
        assert len({e.condition for e in runs}) == 3 and {"overcast", "dusk"} <= skies, slug
        assert {e.method for e in runs} == set(METHODS)
    assert used == set(NETWORK_ROUTES)
    assert len(reverse) >= 3  # three missions with a leg in reverse
    with pytest.raises(ValueError, match="mission"):
        Experiment("network", "m", "medium", TABLE_II[0], "zk", mission=items[0].mission)


def test_quick_matrix_is_small_and_on_the_short_route() -> None:
    items = quick_matrix()
    assert 4 <= len(items) <= 6
    assert routes_needed(items) == ("short",)


def test_condition_validation() -> None:
    with pytest.raises(ValueError, match="HH:MM"):
        Condition("noon", "sunny")
    with pytest.raises(ValueError, match="sky"):
        Condition("12:00", "foggy")
    with pytest.raises(ValueError, match="range"):
        Condition("25:00", "sunny")


def test_resolve_condition_tolerates_padding_and_spelling() -> None:
    available = ["9:14-sunny", "10:20-partly_sunny", "12:37-sunny"]
    assert resolve_condition(Condition("09:14", "sunny"), available) == "9:14-sunny"
    assert resolve_condition(Condition("10:20", "partly-sunny"), available) == "10:20-partly_sunny"
    with pytest.raises(ValueError, match="available"):
        resolve_condition(Condition("17:57", "dusk"), available)


def test_corruption_scales_and_validation() -> None:
    c = OdometryCorruption(left_slip=0.05, right_radius_error=0.02)
    left, right = c.encoder_scale()
    assert left == pytest.approx(1 / 0.95)
    assert right == pytest.approx(1.02)
    assert "slip L5%" in c.label() and "radius" in c.label()
    assert OdometryCorruption().is_identity
    with pytest.raises(ValueError):
        OdometryCorruption(left_slip=0.7)
    rough = OdometryCorruption(rough_slip=0.03)
    assert not rough.is_identity and rough.encoder_scale() == (1.0, 1.0)
    assert rough.label() == "rough ground 3%"
    with pytest.raises(ValueError, match="rough_slip"):
        OdometryCorruption(rough_slip=-0.01)


def test_experiment_validation() -> None:
    with pytest.raises(ValueError, match="method"):
        Experiment("quick", "q", "short", Condition("9:14", "sunny"), "nearest")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="group"):
        Experiment("bogus", "q", "short", Condition("9:14", "sunny"), "zk")


def test_every_condition_of_the_matrices_exists_in_the_simulator() -> None:
    from server.eval.closed_loop import sim_condition
    from server.eval.experiments import TEACH_CONDITION

    names = {sim_condition(e.condition) for e in full_matrix() + quick_matrix()}
    assert sim_condition(TEACH_CONDITION) == "12:37-sunny"
    assert "09:14-sunny" in names and "16:20-overcast" in names
    assert len(names) == 32
