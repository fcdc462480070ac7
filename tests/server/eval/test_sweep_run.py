"""One real sweep end to end: the exposure axis at 2 points, both methods, through the same
teaching and job runner as `retrace eval` (the first 10 m of the plaza's short route)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from server.eval.options import EvalOptions
from server.eval.sweep_run import run_sweeps
from server.eval.sweeps import AXES, BREAK_LATERAL_CM


@pytest.mark.slow
def test_a_quick_exposure_sweep_runs_both_methods_and_writes_its_files(tmp_path: Path) -> None:
    axis = replace(AXES["exposure"], quick_values=(0.0, 2.0))
    options = EvalOptions(quick=True, seed=0, out_dir=tmp_path, workers=2, world="plaza",
                          progress=False)  # fmt: skip
    outcome = run_sweeps([axis], options, route_length_m=10.0)
    doc = json.loads((tmp_path / "sweeps.json").read_text())
    assert doc == json.loads(json.dumps(outcome.doc)) and doc["seed"] == 0
    (sweep,) = doc["sweeps"]
    assert (sweep["name"], sweep["unit"]) == ("exposure", "stops")
    points = [(p["value"], p["method"]) for p in sweep["points"]]
    assert points == [(0.0, "zk"), (0.0, "matsumoto"), (2.0, "zk"), (2.0, "matsumoto")]
    for p in sweep["points"]:
        if p["completed"]:
            assert p["lateral_all_cm"]["steps"] > 50 and p["stop_reason"] is None
    zk0 = sweep["points"][0]
    assert zk0["completed"] and zk0["lateral_cm"]["max"] < BREAK_LATERAL_CM
    assert zk0["lateral_cm"]["max"] == zk0["lateral_all_cm"]["max"]
    assert sweep["breaking_point"]["zk"] in (None, 2.0)
    assert set(sweep["breaking_point"]) == {"zk", "matsumoto"}
    assert (tmp_path / "sweep-exposure.png").stat().st_size > 10_000
    report = (tmp_path / "sweeps.md").read_text()
    assert "| exposure | 0, 2 stops |" in report and "sweep-exposure.png" in report
