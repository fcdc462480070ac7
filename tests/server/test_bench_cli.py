"""`retrace bench --json` prints exactly one JSON object, even when an entry prints banners."""

from __future__ import annotations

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
