"""Shared fixtures: settings on the simulator with a temporary data folder."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from server.config import ServerSettings, Settings

#: The `Host` that Starlette's TestClient always sends on WebSockets (and by default on
#: HTTP): the console refuses unknown hosts, so the tests name it as an allowed one.
TEST_CLIENT_HOST = "testserver"

SHARED_DIR = Path(__file__).resolve().parents[2] / "shared"


def require_shared(path: Path) -> Path:
    """`path` (under `SHARED_DIR`) for a test that needs it: skipped on a user's machine,
    where ../shared is absent, but a failure under ``CI=true`` (CI has it: a test that
    silently stops running there is a test lost)."""
    if path.exists():
        return path
    message = f"{path} is not present (../shared next to the repository)"
    if os.environ.get("CI") == "true":
        pytest.fail(message + ": CI must have it")
    pytest.skip(message)


@pytest.fixture
def settings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Settings:
    """Simulator settings whose data folder is a fresh temporary directory."""
    monkeypatch.delenv("RETRACE_CONFIG", raising=False)
    return Settings(
        hardware="sim",
        routes_db=tmp_path / "routes_db",
        server=ServerSettings(allowed_hosts=[TEST_CLIENT_HOST]),
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (`make test`), the modules that hold a `slow` test go first, so that
    the last module handed out is a short one and the workers finish together."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    slow = {item.nodeid.split("::")[0] for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.nodeid.split("::")[0] not in slow)  # stable
