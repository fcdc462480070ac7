"""Settings come from defaults, a TOML file and RETRACE_ environment variables."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from server.config import Settings


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    for name in ("RETRACE_CONFIG", "RETRACE_ROUTES_DB", "RETRACE_HARDWARE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)


def test_defaults_are_the_simulator_on_loopback() -> None:
    settings = Settings()
    assert settings.hardware == "sim"
    assert settings.routes_db == Path("routes_db")
    assert settings.server.host == "127.0.0.1"
    assert settings.server.port == 8000
    assert settings.server.is_loopback


def test_environment_overrides_with_prefix_and_nested_delimiter(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("RETRACE_ROUTES_DB", str(tmp_path / "data"))
    monkeypatch.setenv("RETRACE_SERVER__PORT", "9123")
    monkeypatch.setenv("RETRACE_SIM__CONDITION", "17:34-dusk")
    settings = Settings()
    assert settings.routes_db == tmp_path / "data"
    assert settings.server.port == 9123
    assert settings.sim.condition == "17:34-dusk"


def test_toml_file_is_read_and_environment_wins(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    config = tmp_path / "site.toml"
    config.write_text('routes_db = "/srv/retrace"\n[server]\nport = 8100\nhost = "0.0.0.0"\n')
    monkeypatch.setenv("RETRACE_CONFIG", str(config))
    monkeypatch.setenv("RETRACE_SERVER__PORT", "8200")
    settings = Settings()
    assert settings.routes_db == Path("/srv/retrace")
    assert settings.server.port == 8200
    assert settings.server.host == "0.0.0.0"
    assert not settings.server.is_loopback


def test_retrace_toml_in_working_directory_is_picked_up(tmp_path: Path) -> None:
    (tmp_path / "retrace.toml").write_text("[sim]\nseed = 7\n")
    assert Settings().sim.seed == 7


def test_missing_named_config_file_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RETRACE_CONFIG", "/nonexistent/retrace.toml")
    with pytest.raises(FileNotFoundError, match="RETRACE_CONFIG"):
        Settings()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"hardware": "roomba"}, "hardware"),
        ({"hardware": "p3at"}, "camera_file"),
        ({"unknown_option": 1}, "unknown_option"),
    ],
)
def test_bad_settings_are_rejected(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        Settings(**kwargs)  # type: ignore[arg-type]
