"""A mission of the ``network`` group through the eval machinery
(`closed_loop.run_experiment` -> `missions_eval.run_mission`): the plaza's `west` and
`east` routes (they meet head to tail at (15, 0)) taught into one database, then a mission
from 4 m along `east` to 10 m along `west`: it turns round on the spot, follows `east` in
reverse to the junction, hands over and follows `west` in reverse."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from server.eval.closed_loop import StackConfig, run_experiment
from server.eval.experiments import NETWORK, Condition, Experiment, Mission
from server.eval.missions_eval import (
    FoundJunction,
    TaughtNetwork,
    extended,
    junctions_markdown,
    teach_network,
)
from server.services.metrics import TaughtPath

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def network(tmp_path_factory: pytest.TempPathFactory) -> tuple[StackConfig, TaughtNetwork]:
    config = StackConfig(
        world="plaza",
        seed=3,
        time_scale=50.0,
        db_root=tmp_path_factory.mktemp("plaza-network"),
        keep_recordings=False,
    )
    return config, teach_network(config, ("west", "east"))


def test_the_scan_finds_where_the_two_routes_meet(
    network: tuple[StackConfig, TaughtNetwork],
) -> None:
    _, net = network
    assert [p[2] for p in net.true_pairs] == [(15.0, 0.0)]
    right = [j for j in net.junctions if j.right]
    assert right, [j.to_json() for j in net.junctions]
    assert {right[0].route_a, right[0].route_b} == {"west", "east"}
    assert right[0].error_m < 0.3 and right[0].gap_m < 0.3
    assert all(j.left_out_m is None for j in right)  # the map check kept the true one


def test_the_junction_table_says_what_the_map_check_left_out(
    network: tuple[StackConfig, TaughtNetwork],
) -> None:
    """A wrong junction the map check left out is listed, placed by the ground truth, with
    how far apart its ends lay on the map; the true meeting still counts as found."""
    _, net = network
    wrong = FoundJunction("west", 3.0, "east", 9.0, 0.0, 0.3, (3.0, 0.0), (24.0, 0.0),
                          (15.0, 0.0), 13.5, left_out_m=21.0)  # fmt: skip
    table = junctions_markdown(replace(net, junctions=(*net.junctions, wrong)))
    assert "✘ left out by the map check (ends 21 m apart on the map)" in table
    assert "Every true meeting of two routes was found." in table
    assert wrong.to_json()["left_out_m"] == 21.0 and not wrong.right


def test_a_mission_turns_round_hands_over_and_ends_at_its_goal(
    network: tuple[StackConfig, TaughtNetwork],
) -> None:
    config, net = network
    mission = Mission(
        "east-to-west", "east", 4.0, "west", 10.0, (("east", "reverse"), ("west", "reverse"))
    )
    experiment = Experiment(
        "network", "network/mission-east-to-west-1", NETWORK, Condition("16:46", "overcast"),
        "zk", mission=mission, waypoint_spacing_m=2.0,
    )  # fmt: skip
    result = run_experiment(config, net, experiment)
    m = result.mission
    print(f"\nmission: {result.samples}, goal {result.end_error_m:.3f} m, {result.stop_reason}")
    assert m is not None and result.completed, result.stop_reason
    assert m.plan_as_expected and m.handovers == 1
    assert m.goal_error_m <= 0.3
    assert abs(m.legs[0].turn_deg) > 150  # it set off facing the other way
    assert result.samples is not None and result.samples.max_cm <= 10.0
    assert result.samples.steps == sum(g.samples.steps for g in m.legs if g.samples)
    doc = result.to_json()
    assert doc["group"] == "network" and doc["goal_error_m"] == pytest.approx(
        m.goal_error_m, abs=1e-3
    )
    assert [g["route"] for g in doc["plan"]] == ["east", "west"]
    assert doc["lateral_all_cm"]["max"] <= 10.0 and len(doc["legs"]) == 2


def test_a_leg_path_is_continued_straight_past_both_ends() -> None:
    xy = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]])
    s = np.array([0.0, 5.0, 10.0])
    path = TaughtPath(xy, s, s + 0.5).between(1.5, 8.5)
    assert path.length_m == pytest.approx(7.0)
    assert path.xy[0] == pytest.approx([1.0, 0.0]) and path.xy[-1] == pytest.approx([5.0, 3.0])
    longer = extended(path, 2.0)
    assert longer.length_m == pytest.approx(11.0)
    assert longer.xy[0] == pytest.approx([-1.0, 0.0]) and longer.xy[-1] == pytest.approx([5.0, 5.0])
    assert longer.route_distance_m[0] == pytest.approx(1.5 - 2.0)  # 2 m before 1.5 m
