"""Shared fixtures: settings on the simulator with a temporary data folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.config import Settings

SHARED_DIR = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture
def settings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Settings:
    """Simulator settings whose data folder is a fresh temporary directory."""
    monkeypatch.delenv("RETRACE_CONFIG", raising=False)
    return Settings(hardware="sim", routes_db=tmp_path / "routes_db")
