"""`retrace bench --json` prints exactly one JSON object, even when an entry prints banners."""

from __future__ import annotations

import functools
import json
from typing import Any

import pytest

from server.cli import main
from server.commands import bench


def chatty_benchmark() -> dict[str, Any]:
    print("a server banner that must not reach stdout")
    return {"chatty_ms": 1.5, "baselines": {"chatty_baseline_ms": 3.0}}


def test_json_output_stays_parseable_when_an_entry_prints(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(bench, "BENCHMARKS", (("chatty", f"{__name__}:chatty_benchmark"),))
    assert main(["bench", "--json"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result == {"baselines": {"chatty_baseline_ms": 3.0}, "chatty_ms": 1.5}
    assert "banner" in captured.err


def test_route_km_runs_the_scale_entry_alone_and_reports_memory_and_update(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 0.2 km route, few steps and no console (the real one is `--route-km 10`)."""
    from server.commands import bench_scale

    quick = functools.partial(bench_scale.scale_benchmarks, steps=40, console=False)
    monkeypatch.setattr(bench_scale, "scale_benchmarks", quick)
    assert main(["bench", "--route-km", "0.2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["route_km"] == 0.2 and result["scale_references"] == 572
    assert "preprocess_ms" not in result  # the scale entry alone
    assert 0 < result["rss_imports_mb"] < result["rss_mb"] <= result["rss_peak_mb"]
    assert result["update_ms"] > 0 and result["update_50m_ms"] > 0
    assert result["update_ratio_0.2km_50m"] > 0
    assert result["scale_drive_m"] == pytest.approx(39 * 0.15, abs=0.5)
    cache = result["scale_cache"]
    assert cache["misses"] >= 1 and cache["hits"] > cache["misses"]
    assert abs(result["localise_0.2km_error_m"]) < 0.5
