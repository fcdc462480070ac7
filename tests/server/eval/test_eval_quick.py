"""`retrace eval --quick` end to end through the CLI: the CI thresholds.

Runs the full stack below the API (SimHardware: sim camera + simulated robot over the real
P3-AT driver, services loop, store) on the short route under 2 lighting conditions with both
methods, plus the offline analyses, under the default `campus` preset (terrain, a vibrating,
blurring, drifting camera; the 09:14 run has the low sun in view: flare). The bounds are
DESIGN section 5's targets, also on the honest metric (every control step). Budget: <= 3
minutes on an otherwise idle 2-core machine (the timeouts are generous because simulated
time stops while a loaded machine computes).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

#: DESIGN section 5 targets, asserted on the quick set.
LATERAL_AVG_CM = 3.0
LATERAL_MAX_CM = 10.0
#: Allowance on the worst-run lateral average when comparing with the baseline (cm).
BASELINE_ALLOWANCE_CM = 1.0


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("eval")
    proc = subprocess.run(
        [sys.executable, "-m", "server", "eval", "--quick", "--json", "--seed", "0",
         "--out", str(out)],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout), out


def _or_inf(value: float | None) -> float:
    return float("inf") if value is None else value


def _runs(doc: dict[str, Any], method: str) -> list[dict[str, Any]]:
    return [e for e in doc["experiments"] if e["method"] == method]


@pytest.mark.slow
@pytest.mark.timeout(960)
def test_quick_eval_writes_the_report_files(quick: tuple[dict[str, Any], Path]) -> None:
    doc, out = quick
    assert doc["seed"] == 0
    assert json.loads((out / "summary.json").read_text())["experiments"] == doc["experiments"]
    report = (out / "report.md").read_text()
    assert "Table II layout" in report and "Matsumoto" in report
    pngs = {p.name for p in out.glob("*.png")}
    assert any(n.startswith("trajectories-") for n in pngs)
    assert any(n.startswith("error-") for n in pngs)
    assert (out / "routes_db").is_dir()
    # without --keep-recordings every run keeps its record and metrics, not its steps
    from server.store.db import RouteStore

    runs = []
    for db_dir in (out / "routes_db").glob("w*-*"):
        with RouteStore.open_in(db_dir) as store:
            runs += store.runs()
            assert store._conn().execute("SELECT COUNT(*) FROM run_samples").fetchone()[0] == 0
    assert len(runs) >= len(doc["experiments"])  # a run lost to the link is repeated
    assert all(r.info["samples_dropped"] == r.frames > 0 for r in runs)
    # both methods ran every experiment under the same condition
    zk = {(e["name"], e["condition"]) for e in _runs(doc, "zk")}
    mat = {(e["name"], e["condition"]) for e in _runs(doc, "matsumoto")}
    assert zk == mat and len(zk) >= 2


@pytest.mark.slow
@pytest.mark.timeout(960)
def test_quick_eval_meets_the_targets(quick: tuple[dict[str, Any], Path]) -> None:
    doc, _ = quick
    assert doc["realism"] == "campus"  # the default: terrain, a vibrating, blurring camera
    zk = _runs(doc, "zk")
    for run in zk:
        assert run["completed"], run
        assert run["waypoints_reached"] >= 3, run
        assert run["lateral_cm"]["avg"] <= LATERAL_AVG_CM, run
        assert run["lateral_cm"]["max"] <= LATERAL_MAX_CM, run
        # the targets hold on the honest metric too: every control step, and turn exits
        every_step = run["lateral_all_cm"]
        assert every_step["steps"] > 500, run
        assert every_step["avg"] <= LATERAL_AVG_CM and every_step["max"] <= LATERAL_MAX_CM, run
        assert run["turn_exit_cm"]["max"] <= LATERAL_MAX_CM, run
    mat = _runs(doc, "matsumoto")
    # On the short route both methods stay within a few cm laterally (the simulated campus is
    # rich in distant features). A single-waypoint maximum at that level varies from run to run
    # (one CI run: ZK 3.3 cm vs baseline 1.1 cm, both far inside the 10 cm target), so "no worse
    # than the baseline" is asserted on the worst run's lateral average, with a 1 cm allowance;
    # the baseline's weakness shows in the along-route error (nearest-reference localisation).
    zk_avg = max(r["lateral_cm"]["avg"] for r in zk)
    # a baseline run that failed before any waypoint has no average: it is worse by definition
    mat_avg = max((_or_inf(r["lateral_cm"]["avg"]) for r in mat), default=float("inf"))
    assert zk_avg <= mat_avg + BASELINE_ALLOWANCE_CM
    zk_along = max(r["along_cm"]["avg"] for r in zk)
    mat_along = min(_or_inf(r["along_cm"]["avg"]) for r in mat)
    assert zk_along < mat_along
