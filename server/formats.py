"""File formats at the shell's edge: camera files and navigation-parameter files (TOML).

`core` holds the typed values and their mappings (`from_dict` / `to_dict`); reading files is
the shell's job (DESIGN section 3: core does no I/O). Layouts: `core.camera` (camera file)
and `core.params` (parameter file).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from core.camera import CameraModel
from core.params import NavParams


def _read_toml(path: str | Path) -> dict[str, Any]:
    with Path(path).open("rb") as handle:
        return tomllib.load(handle)


def read_camera_model(path: str | Path) -> CameraModel:
    """The camera model in the camera file at `path`.

    Raises
    ------
    OSError : the file cannot be read (`FileNotFoundError` when it does not exist).
    ValueError : not TOML (`tomllib.TOMLDecodeError`) or not a valid camera file.
    """
    return CameraModel.from_dict(_read_toml(path))


def read_nav_params(path: str | Path) -> NavParams:
    """Navigation parameters from the parameter file at `path` (missing keys = defaults).

    Raises
    ------
    OSError : the file cannot be read (`FileNotFoundError` when it does not exist).
    ValueError : not TOML (`tomllib.TOMLDecodeError`), an unknown group or key, or a bad value.
    """
    return NavParams.from_dict(_read_toml(path))
