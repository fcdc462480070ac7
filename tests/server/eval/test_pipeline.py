"""The pipeline's option handling and output files (no closed loop here)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from server.cli import build_parser
from server.commands.eval import options_from_args
from server.eval.options import EvalOptions
from server.eval.pipeline import parse_groups, run_eval, select_experiments


def test_cli_options() -> None:
    args = build_parser().parse_args(
        ["eval", "--quick", "--seed", "7", "--out", "x", "--json", "--workers", "1"]
    )
    opts = options_from_args(args)
    assert opts.quick and opts.seed == 7 and opts.out_dir == Path("x") and opts.keep_db
    assert opts.workers == 1 and opts.time_scale > 0
    default = options_from_args(build_parser().parse_args(["eval"]))
    assert not default.keep_db and not default.quick and not default.keep_recordings
    keep = options_from_args(build_parser().parse_args(["eval", "--out", "x", "--keep-recordings"]))
    assert keep.keep_db and keep.keep_recordings
    with pytest.raises(ValueError, match="time-scale"):
        options_from_args(build_parser().parse_args(["eval", "--time-scale", "0"]))


def test_group_filter() -> None:
    assert parse_groups("lighting, long") == ("lighting", "long")
    assert parse_groups(None) is None
    items = select_experiments(EvalOptions(groups=("long",)))
    assert {e.group for e in items} == {"long"} and len(items) == 14
    with pytest.raises(ValueError, match="no experiments"):
        select_experiments(EvalOptions(quick=True, groups=("long",)))
    picked = select_experiments(EvalOptions(only=("ground_truth/8", "long/1")))
    assert sorted(e.key for e in picked) == [
        "ground_truth/8:matsumoto",
        "ground_truth/8:zk",
        "long/1:matsumoto",
        "long/1:zk",
    ]
    with pytest.raises(ValueError, match="named"):
        select_experiments(EvalOptions(only=("nope",)))


def test_the_indoor_group_runs_only_where_the_lab_has_its_interior() -> None:
    indoor = select_experiments(EvalOptions(groups=("indoor",)))  # campus, the default
    assert {e.route for e in indoor} == {"lab"} and len(indoor) == 14
    everything = select_experiments(EvalOptions(realism="easy"))
    assert "indoor" not in {e.group for e in everything} and len(everything) > 100
    assert "lab" not in {e.world_route for e in everything}  # no interior, no lab route
    assert len(select_experiments(EvalOptions())) == len(everything) + 14 + 6  # + selection
    lab_selection = select_experiments(EvalOptions(only=("selection/lab-adaptive-1",)))
    assert [e.route for e in lab_selection] == ["lab+adaptive"]
    with pytest.raises(ValueError, match="indoor need the lab's interior: use --realism campus"):
        select_experiments(EvalOptions(groups=("indoor", "long"), realism="easy"))
    with pytest.raises(ValueError, match="selection/lab-adaptive-1 need the lab's interior"):
        select_experiments(EvalOptions(only=("selection/lab-adaptive-1",), realism="easy"))
    shorter = select_experiments(EvalOptions(groups=("selection",), realism="easy"))
    assert len(shorter) == 12  # the selection group keeps its outdoor routes


def test_method_filter() -> None:
    zk = select_experiments(EvalOptions(groups=("long",), methods=("zk",)))
    assert {e.method for e in zk} == {"zk"} and len(zk) == 7
    both = select_experiments(EvalOptions(groups=("long",), methods=("matsumoto", "zk")))
    assert len(both) == 14
    parsed = options_from_args(build_parser().parse_args(["eval", "--methods", "zk"]))
    assert parsed.methods == ("zk",)
    with pytest.raises(ValueError, match="methods must be some of zk, matsumoto"):
        EvalOptions(methods=("zhang",))
    with pytest.raises(ValueError, match="no experiments of methods"):
        select_experiments(EvalOptions(groups=("selection",), methods=("matsumoto",)))


def test_offline_only_run_writes_report_and_strict_json(tmp_path: Path) -> None:
    opts = EvalOptions(
        out_dir=tmp_path, convergence=False, icc=False, closed_loop=False, progress=False, seed=5
    )
    outcome = run_eval(opts)
    doc = json.loads(outcome.summary_path.read_text())
    assert doc["seed"] == 5 and doc["experiments"] == []
    assert outcome.report_path.read_text().startswith("# Retrace evaluation")


def test_a_failing_analysis_fails_the_evaluation(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No report that silently lacks a section: an analysis that cannot run (here a missing
    module) is an error of `retrace eval`, not a note in its report."""
    import server.eval.convergence as convergence

    def missing(out_dir: Path) -> None:
        raise ImportError("No module named 'core.convergence'")

    monkeypatch.setattr(convergence, "convergence_section", missing)
    opts = EvalOptions(
        out_dir=tmp_path, convergence=True, icc=False, closed_loop=False, progress=False
    )
    with pytest.raises(ImportError, match=r"core\.convergence"):
        run_eval(opts)
    assert not (tmp_path / "summary.json").exists()
