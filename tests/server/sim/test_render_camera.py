"""SimCamera implements the Camera protocol; `retrace sim render` writes frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from core.types import Pose2D
from server.cli import main
from server.drivers.base import Camera
from server.drivers.errors import DriverIOError
from server.formats import read_camera_model
from server.sim.camera import SimCamera
from server.sim.render import Renderer
from server.sim.world import build_world

CAMERA_FILE = Path(__file__).resolve().parents[3] / "server" / "data" / "sim_camera.toml"


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(build_world("plaza", 0), read_camera_model(CAMERA_FILE), "12:37-sunny")


def test_sim_camera_renders_at_the_true_pose_and_clock(renderer: Renderer) -> None:
    clock = [0.0]
    pose = [Pose2D(0.0, 0.0, 0.0)]
    cam = SimCamera(renderer, lambda: pose[0], lambda: clock[0], frame_period_s=0.1)
    assert isinstance(cam, Camera)
    with pytest.raises(DriverIOError):
        cam.read()
    with cam:
        f1 = cam.read()
        assert f1.image.shape == (480, 640, 3) and f1.stamp_s == 0.0
        clock[0] = 0.05
        assert cam.read() is f1  # same frame period: same frame
        clock[0] = 0.12
        pose[0] = Pose2D(5.0, 0.0, 1.0)
        f2 = cam.read()
        assert f2.sequence == f1.sequence + 1 and f2.stamp_s == pytest.approx(0.1)
        assert not np.array_equal(f1.image, f2.image)
    with pytest.raises(DriverIOError):
        cam.read()
    with pytest.raises(ValueError):
        SimCamera(renderer, lambda: pose[0], lambda: 0.0, frame_period_s=-1.0)


def test_cli_lists_worlds_and_conditions(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "render", "--list"]) == 0
    out = capsys.readouterr().out
    assert "campus" in out and "12:37-sunny" in out and "17:57-dusk" in out


def test_cli_renders_raw_and_panorama(tmp_path: Path) -> None:
    raw, pano = tmp_path / "raw.png", tmp_path / "pano.png"
    assert main(["sim", "render", "--world", "plaza", "--pose", "0,0,0", "-o", str(raw)]) == 0
    assert (
        main(
            [
                "sim",
                "render",
                "--world",
                "plaza",
                "--pose=-5,0,90",
                "--panorama",
                "--condition",
                "13:57-overcast",
                "-o",
                str(pano),
            ]
        )
        == 0
    )
    assert cv2.imread(str(raw)).shape == (480, 640, 3)
    assert cv2.imread(str(pano), cv2.IMREAD_UNCHANGED).shape == (70, 360)


def test_cli_bad_condition_and_pose(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "x.png")
    assert main(["sim", "render", "--pose", "0,0,0", "--condition", "12:37-rainy", "-o", out]) == 2
    assert "12:37-sunny" in capsys.readouterr().err
    assert main(["sim", "render", "--pose", "0,0", "-o", out]) == 2
    assert "X,Y,THETA_DEG" in capsys.readouterr().err


def test_a_teleport_invalidates_the_frame_of_the_current_period(renderer: Renderer) -> None:
    """Within one frame period a read reuses the frame; after `invalidate` (the simulator
    moved the robot) it renders the new pose at once, so a start check never sees the old
    place (the flaky "placed at the start, then refused" of the console test)."""
    pose = [Pose2D(0.0, 0.0, 0.0)]
    cam = SimCamera(renderer, lambda: pose[0], lambda: 0.05, frame_period_s=10.0)
    with cam:
        f1 = cam.read()
        pose[0] = Pose2D(5.0, 0.0, 1.0)
        assert cam.read() is f1
        cam.invalidate()
        f2 = cam.read()
        assert f2.sequence == f1.sequence + 1 and f2.stamp_s == f1.stamp_s
        assert not np.array_equal(f1.image, f2.image)
