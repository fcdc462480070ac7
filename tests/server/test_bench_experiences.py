"""`retrace bench --only experiences`: the update with 1 and 3 experiences (issue 18)."""

from __future__ import annotations

import math

from server.commands.bench_experiences import experience_benchmarks


def test_the_entry_reports_both_updates_and_their_ratio() -> None:
    out = experience_benchmarks(quick=True)
    assert set(out) == {
        "update_experiences1_ms", "update_experiences3_ms", "update_experiences1_cpu_ms",
        "update_experiences3_cpu_ms", "update_experiences_ratio_3_1",
    }
    assert all(math.isfinite(v) and v > 0 for v in out.values())
    ratio = out["update_experiences3_cpu_ms"] / out["update_experiences1_cpu_ms"]
    assert math.isclose(out["update_experiences_ratio_3_1"], ratio, rel_tol=0.01)
