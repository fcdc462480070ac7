"""`retrace camera fit|check` from the command line (the check closes the loop on the
simulator: a camera file with the wrong bearing sign is caught, the right one passes)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from core.camera import CameraModel
from core.types import Pose2D
from server.cli import main
from server.data import SIM_CAMERA_FILE
from server.formats import read_camera_model
from server.sim.render import Renderer
from server.sim.world import World, build_world


@pytest.fixture(scope="module")
def world() -> World:
    return build_world("plaza", 0)


@pytest.fixture(scope="module")
def frames(tmp_path_factory: pytest.TempPathFactory, world: World) -> list[Path]:
    folder = tmp_path_factory.mktemp("raw")
    model = CameraModel(center_px=(300.0, 250.0))
    renderer = Renderer(world, model, "12:37-sunny")
    out = []
    for k in range(2):
        path = folder / f"raw{k}.png"
        cv2.imwrite(str(path), renderer.render_raw(Pose2D(k, 0, 0.5 * k), 0.2 * k))
        out.append(path)
    return out


def test_fit_json_is_one_document(frames: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["camera", "fit", *map(str, frames), "--json"]) == 0
    captured = capsys.readouterr()
    record = json.loads(captured.out)  # exactly one JSON document on stdout
    assert list(record)[:4] == ["center_px", "radius_px", "residual_px", "frames_used"]
    assert record["center_px"] == pytest.approx([300.0, 250.0], abs=1.0)
    assert record["radius_px"] == pytest.approx([53.54, 218.46], abs=2.0)
    assert record["frames_used"] == 2 and record["residual_px"] < 1.0
    assert "fitting" in captured.err  # progress goes to stderr


def test_fit_writes_a_camera_file_with_the_open_keys_flagged(
    frames: list[Path], tmp_path: Path
) -> None:
    out = tmp_path / "camera.toml"
    assert main(["camera", "fit", str(frames[0]), "-o", str(out)]) == 0
    text = out.read_text()
    model = read_camera_model(out)
    assert model.center_px == pytest.approx((300.0, 250.0), abs=1.0)
    assert model.elevation_deg == (-50.0, 20.0) and model.width_px == 360
    flagged = [ln.split("=")[0].strip() for ln in text.splitlines() if "STILL TO BE SET" in ln]
    assert flagged == ["forward_deg", "bearing_clockwise"]
    assert main(["camera", "fit", str(frames[0]), "-o", str(out), "--forward-deg", "-30"]) == 0
    assert read_camera_model(out).forward_deg == 330.0
    assert "forward_deg" not in [
        line.split("=")[0].strip() for line in out.read_text().splitlines() if "STILL" in line
    ]


def test_fit_errors_are_sentences(
    frames: list[Path], world: World, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cropped = tmp_path / "cropped.png"
    renderer = Renderer(world, CameraModel(center_px=(40.0, 240.0)), "12:37-sunny")
    cv2.imwrite(str(cropped), renderer.render_raw(Pose2D(0, 0, 0)))
    assert main(["camera", "fit", str(cropped), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "the mirror is cropped" in captured.err
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 90, np.uint8))
    assert main(["camera", "fit", str(blank)]) == 2
    assert "no mirror found" in capsys.readouterr().err
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.imread(str(frames[0]))[:400])
    assert main(["camera", "fit", str(frames[0]), str(small)]) == 2
    assert "differ in size" in capsys.readouterr().err
    assert main(["camera", "fit", str(tmp_path / "missing.png")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_check_on_the_simulator_catches_a_wrong_bearing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(SIM_CAMERA_FILE.read_text().replace("clockwise = true", "clockwise = false"))
    fast = ["--rate-dps", "30", "--json"]
    assert main(["camera", "check", "--sim", "--camera", str(wrong), *fast]) == 1
    record = json.loads(capsys.readouterr().out)
    assert record["bearing_ok"] is False and record["corrected_bearing_clockwise"] is True
    assert 25.0 < record["commanded_deg"] < 35.0
    assert record["measured_deg"] == pytest.approx(-record["commanded_deg"], abs=2.0)
    assert record["written"] is None and "clockwise = false" in wrong.read_text()

    assert main(["camera", "check", "--sim", "--camera", str(SIM_CAMERA_FILE), *fast]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["bearing_ok"] is True and record["scale_ok"] is True
    assert record["measured_deg"] == pytest.approx(record["commanded_deg"], abs=2.0)

