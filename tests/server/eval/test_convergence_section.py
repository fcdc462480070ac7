"""Section (a): numbers of the Figs. 7-8 trajectories and the Fig. 6 summary."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from server.eval.convergence import trajectory_stats


def test_trajectory_stats_known_answer() -> None:
    x = np.linspace(0.0, 10.0, 11)
    y = np.array([0.5, 0.45, 0.4, 0.3, 0.25, 0.2, 0.1, 0.05, 0.0, 0.0, 0.0])
    heading = np.array([0.0, -0.1, -0.1, -0.1, 0.05, -0.1, -0.1, -0.05, 0.0, 0.0, 0.0])
    st = trajectory_stats(x, y, heading)
    assert st.final_offset_m == 0.0
    assert st.halved_at_m == 4.0
    assert st.max_heading_away == pytest.approx(math.sin(0.05))
    assert st.heading_variation_rad == pytest.approx(0.1 + 0.15 + 0.15 + 0.05 + 0.05)


def test_never_halved_is_nan() -> None:
    st = trajectory_stats(np.arange(3.0), np.full(3, 0.5), np.zeros(3))
    assert math.isnan(st.halved_at_m) and st.max_heading_away == 0.0


def test_section_reports_fig6_and_both_methods(tmp_path: Path) -> None:
    from server.eval.convergence import convergence_section

    section = convergence_section(tmp_path)
    fig6 = section.data["convergence"]["fig6"]
    assert 0.4 < fig6["error_deg_at_4x_separation"] < 0.6
    rows = section.data["convergence"]["figs7_8"]
    assert {(r["layout"], r["method"]) for r in rows} == {
        (lay, m) for lay in ("symmetric", "asymmetric") for m in ("zk", "matsumoto")
    }
    zk = next(r for r in rows if r["layout"] == "asymmetric" and r["method"] == "zk")
    mat = next(r for r in rows if r["layout"] == "asymmetric" and r["method"] == "matsumoto")
    # the paper's Fig. 8 claim: ZK never heads away and moves more smoothly
    assert zk["max_heading_away"] <= 0.0 < mat["max_heading_away"]
    assert zk["heading_variation_rad"] < mat["heading_variation_rad"]
    assert len(list(tmp_path.glob("fig*.png"))) == 3
