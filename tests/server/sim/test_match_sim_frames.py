"""`retrace match` on raw simulator frames, with the simulator's camera file by default."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import pytest

from core.types import Pose2D
from server.cli import main
from server.data import SIM_CAMERA_FILE
from server.formats import read_camera_model
from server.sim.render import Renderer
from server.sim.world import build_world


@pytest.mark.parametrize("turn_deg", [-10.0, 25.0])
def test_match_recovers_a_known_turn_between_two_raw_frames(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], turn_deg: float
) -> None:
    renderer = Renderer(
        build_world("campus", seed=0), read_camera_model(SIM_CAMERA_FILE), "12:37-sunny", seed=3
    )
    reference, current = tmp_path / "ref.png", tmp_path / "cur.png"
    cv2.imwrite(str(reference), renderer.render_raw(Pose2D(5.0, 0.0, 0.0), 0.0))
    turned = Pose2D(5.0, 0.0, math.radians(turn_deg))
    cv2.imwrite(str(current), renderer.render_raw(turned, 0.1))

    assert main(["match", str(reference), str(current), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["current"] == str(current)
    assert result["shift_deg"] == pytest.approx(turn_deg, abs=0.5)
