"""Fixtures shared by the simulator's tests: the simulator's camera model and the small plaza."""

from __future__ import annotations

from pathlib import Path

import pytest

from core.camera import CameraModel
from server.formats import read_camera_model
from server.sim.world import World, build_world

CAMERA_FILE = Path(__file__).resolve().parents[3] / "server" / "data" / "sim_camera.toml"


@pytest.fixture(scope="module")
def model() -> CameraModel:
    """The simulator's camera file model."""
    return read_camera_model(CAMERA_FILE)


@pytest.fixture(scope="module")
def plaza() -> World:
    """The small plaza world, seed 0."""
    return build_world("plaza", seed=0)
