"""summary.json schema and report.md tables from hand-built results."""

from __future__ import annotations

import json
import math

import numpy as np

from server.eval.experiments import Condition, Experiment
from server.eval.report import Figure, render, table_ii
from server.eval.results import (
    ExperimentResult,
    check_targets,
    dumps,
    failed_result,
    summarise_groups,
    summary,
)
from server.services.ground_truth import WaypointErrors


def result(
    method: str,
    lateral_cm: list[float],
    along_cm: list[float],
    *,
    done: bool = True,
    group: str = "ground_truth",
    name: str = "ground_truth/1",
) -> ExperimentResult:
    e = Experiment(
        group,
        name,
        "medium",
        Condition("16:20", "overcast"),
        method,  # type: ignore[arg-type]
        label="Exp. 1",
    )
    n = len(lateral_cm)
    wp = WaypointErrors(
        np.arange(1.0, n + 1) * 10, np.array(lateral_cm) / 100, np.array(along_cm) / 100
    )
    return ExperimentResult(
        e,
        done,
        "completed" if done else "stopped",
        1.0 if done else 0.4,
        None if done else "localisation lost",
        wp,
    )


def test_summary_has_the_design_schema_and_is_strict_json() -> None:
    results = [
        result("zk", [1.0, -2.0, 3.0], [7.0, -7.0, math.nan]),
        result("matsumoto", [5.0, math.nan, -12.0], [14.0, 0.0, 0.0], done=False),
    ]
    doc = json.loads(dumps(summary(results, 3, quick=False)))
    assert doc["seed"] == 3
    first = doc["experiments"][0]
    assert {"name", "method", "condition", "completed", "lateral_cm", "along_cm"} <= set(first)
    assert first["condition"] == "16:20-overcast"
    assert first["lateral_cm"] == {"max": 3.0, "avg": 2.0, "std": 0.82}
    assert first["along_cm"]["avg"] == 7.0
    second = doc["experiments"][1]
    assert second["completed"] is False
    assert second["waypoints_reached"] == 2
    assert second["lateral_cm"]["max"] == 12.0


def test_failed_result_serialises_with_nulls() -> None:
    e = Experiment("quick", "quick/01", "short", Condition("9:14", "sunny"), "zk")
    doc = failed_result(e, "boom").to_json()
    assert doc["completed"] is False and doc["lateral_cm"]["avg"] is None
    assert doc["error"] == "boom"
    json.loads(dumps({"experiments": [doc]}))


def test_group_pooling_and_targets() -> None:
    results = [
        result("zk", [1.0, 2.0], [0.0, 0.0], name="ground_truth/1"),
        result("zk", [4.0, 4.0], [0.0, 0.0], name="ground_truth/2"),
        result("matsumoto", [9.0, 11.0], [0.0, 0.0], name="ground_truth/1"),
    ]
    groups = {g.method: g for g in summarise_groups(results)}
    assert groups["zk"].runs == 2 and groups["zk"].completed == 2
    assert groups["zk"].lateral_cm.avg == 2.75
    assert groups["zk"].worst_run_lateral_avg_cm == 4.0
    zk = check_targets(results, "zk")
    assert not zk.avg_ok and zk.max_ok and zk.all_completed
    mat = check_targets(results, "matsumoto")
    assert not mat.max_ok


def test_table_ii_layout_has_one_row_per_run() -> None:
    results = [result("zk", [10.0, 4.0, 0.0], [24.0, 8.0, 0.0])]
    table = table_ii(results, "zk", "ground_truth")
    lines = table.splitlines()
    assert lines[0].startswith("| Exp. | Time | Weather |")
    assert len(lines) == 3
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[:6] == ["Exp. 1", "16:20", "Overcast", "10.0", "4.7", "4.1"]
    assert cells[6] == "24.0"


def test_report_contains_sections_figures_and_failure_reason() -> None:
    results = [result("zk", [1.0], [1.0]), result("matsumoto", [30.0], [5.0], done=False)]
    md = render(
        results,
        seed=0,
        quick=False,
        figures=[Figure("Trajectories", "traj.png", "taught vs repeated")],
        sections=[("Convergence analysis", "Fig. 6 ...")],
    )
    assert "## Targets" in md and "Table II layout" in md
    assert "Success rate: Zhang-Kleeman 1/1, Matsumoto baseline 0/1." in md
    assert "localisation lost" in md
    assert "![Trajectories](traj.png)" in md
    assert "## Convergence analysis\n\nFig. 6 ..." in md


def test_targets_apply_to_every_step_and_the_tables_show_both() -> None:
    """Waypoints at 1-2 cm while a turn exit reached 14 cm: the target is missed, and the
    summary and the report say so beside the waypoint figures."""
    from dataclasses import replace

    from server.eval.report import side_by_side, targets_section
    from server.services.sample_errors import SampleErrors

    every = SampleErrors(14.0, 2.5, 9.0, 400, 0.0, 14.0, 2)
    results = [replace(result("zk", [1.0, 2.0], [0.0, 0.0]), samples=every)]
    zk = check_targets(results, "zk")
    assert zk.max_ok and not zk.all_max_ok and zk.all_avg_ok
    assert (zk.all_max_cm, zk.all_avg_cm) == (14.0, 2.5)
    doc = json.loads(dumps(summary(results, 0, quick=True)))
    first = doc["experiments"][0]
    assert first["lateral_all_cm"] == {
        "max": 14.0, "avg": 2.5, "p95": 9.0, "steps": 400, "skipped_start_m": 0.0
    }  # fmt: skip
    assert first["turn_exit_cm"] == {"max": 14.0, "turns": 2}
    assert "| 14.0 ✘ |" in targets_section(results)
    row = side_by_side(results, "ground_truth").splitlines()[2]
    assert "| 2.0 | 14.0 | 14.0 |" in row  # waypoint max, every step, turn exits
    unmeasured = json.loads(dumps(summary([result("zk", [1.0], [0.0])], 0, quick=True)))
    assert unmeasured["experiments"][0]["lateral_all_cm"]["max"] is None
