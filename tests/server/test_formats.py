"""Camera and parameter files are read at the shell's edge (`server.formats`), not in core."""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Callable
from pathlib import Path

import pytest

from core.camera import CameraModel
from core.params import NavParams
from server.data import SIM_CAMERA_FILE
from server.formats import read_camera_model, read_nav_params

CORE = Path(__file__).resolve().parents[2] / "core"


def test_readers_equal_the_mappings_they_read(tmp_path: Path) -> None:
    with SIM_CAMERA_FILE.open("rb") as handle:
        assert read_camera_model(SIM_CAMERA_FILE) == CameraModel.from_dict(tomllib.load(handle))
    path = tmp_path / "nav.toml"
    path.write_text('method = "matsumoto"\n[steering]\ngain = 2\n')
    assert read_nav_params(str(path)) == NavParams.from_dict(
        {"method": "matsumoto", "steering": {"gain": 2}}
    )


@pytest.mark.parametrize("reader", [read_camera_model, read_nav_params])
def test_missing_and_malformed_files(reader: Callable[[Path], object], tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        reader(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[mirror\n")
    with pytest.raises(tomllib.TOMLDecodeError):  # a ValueError
        reader(bad)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[nonsense]\nx = 1\n")
    with pytest.raises(ValueError, match=r"unknown|needs a"):
        reader(unknown)


def test_core_imports_nothing_of_the_shell() -> None:
    """Every import in core, also inside functions: no files, no web, no hardware."""
    shell = {"server", "pydantic", "fastapi", "viser", "serial", "tomllib"}
    for module in sorted(CORE.glob("*.py")):
        tree = ast.parse(module.read_text())
        top = [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
        names = {a.name for n in top if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module or "" for n in top if isinstance(n, ast.ImportFrom)}
        roots = {name.split(".")[0] for name in names}
        assert not roots & shell, f"{module.name} imports {sorted(roots & shell)}"
