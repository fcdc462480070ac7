"""Camera setup services: the camera-file text, the turn check on a scripted rig."""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest

from core.camera import CameraModel
from core.types import Pose2D
from server.services.camera_setup import (
    TurnRig,
    format_camera_file,
    turn_check,
    write_camera_file,
)
from server.sim.render import Renderer
from server.sim.world import build_world


def test_camera_file_text_round_trips_and_flags_pending_keys(tmp_path: Path) -> None:
    model = CameraModel(center_px=(301.256, 240.5), radius_px=(50.0, 200.0), forward_deg=12.5)
    text = format_camera_file(model, header=["made by a test"], pending=["bearing_clockwise"])
    assert text.startswith("# made by a test\n[mirror]\n")
    assert CameraModel.from_dict(tomllib.loads(text)) == replace(model, center_px=(301.26, 240.5))
    [flagged] = [line for line in text.splitlines() if "STILL TO BE SET" in line]
    assert flagged.startswith("bearing_clockwise = true")
    path = write_camera_file(tmp_path / "sub" / "camera.toml", text)
    assert path.read_text() == text
    with pytest.raises(ValueError, match="mirror"):
        write_camera_file(path, "[unwarp]\nwidth_px = 360\n")
    assert path.read_text() == text  # a bad text never replaces a good file
    assert [p.name for p in path.parent.iterdir()] == ["camera.toml"]


class ScriptedRobot:
    """Turns at the commanded rate in simulated time; the camera renders the true heading."""

    def __init__(self, renderer: Renderer) -> None:
        self.renderer = renderer
        self.t = 0.0
        self.theta = 0.3
        self.omega = 0.0
        self.commands: list[float] = []

    def sleep(self, s: float) -> None:
        self.t += s
        self.theta += self.omega * s

    def turn(self, w: float) -> None:
        self.commands.append(w)
        self.omega = w

    def rig(self) -> TurnRig:
        return TurnRig(
            read_frame=lambda: self.renderer.render_raw(Pose2D(0, 0, self.theta), self.t),
            heading_rad=lambda: self.theta,
            turn=self.turn,
            sleep=self.sleep,
        )


@pytest.mark.parametrize("turn_deg", [30.0, -20.0])
def test_turn_check_on_a_scripted_robot(turn_deg: float) -> None:
    renderer = Renderer(build_world("plaza", 0), CameraModel(), "13:57-overcast")
    robot = ScriptedRobot(renderer)
    result = turn_check(robot.rig(), CameraModel(), turn_deg=turn_deg)
    c = result.check
    assert c.bearing_ok and c.scale_ok
    assert abs(c.commanded_deg) == pytest.approx(abs(turn_deg), abs=2.5)  # brakes early
    assert c.measured_deg == pytest.approx(c.commanded_deg, abs=1.0)
    assert robot.commands[-1] == 0.0 and robot.omega == 0.0  # always stopped at the end
    assert all(math.copysign(1, w) == math.copysign(1, turn_deg) for w in robot.commands if w)
    wrong = turn_check(
        ScriptedRobot(renderer).rig(),
        replace(CameraModel(), bearing_clockwise=False),
        turn_deg=turn_deg,
    )
    assert not wrong.check.bearing_ok and wrong.corrected.bearing_clockwise is True
    assert result.record()["bearing_ok"] is True and "summary" in result.record()


def test_turn_check_refuses_bad_turns_and_stops_on_timeout() -> None:
    renderer = Renderer(build_world("plaza", 0), CameraModel(), "13:57-overcast")
    with pytest.raises(ValueError, match=r"5\.\.80"):
        turn_check(ScriptedRobot(renderer).rig(), CameraModel(), turn_deg=120.0)
    stuck = ScriptedRobot(renderer)
    rig = replace(stuck.rig(), heading_rad=lambda: 0.0)  # the wheels slip: no odometry
    with pytest.raises(TimeoutError, match="did not turn"):
        turn_check(rig, CameraModel(), timeout_s=1.0)
    assert stuck.commands[-1] == 0.0
