"""Camera-setup REST endpoints against the real Runtime on the simulator."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from core.camera_check import rotation_shift_deg
from server.app import create_app
from server.config import CameraSettings, ServerSettings, Settings
from server.data import SIM_CAMERA_FILE
from server.formats import read_camera_model
from tests.conftest import TEST_CLIENT_HOST

SIM = read_camera_model(SIM_CAMERA_FILE)
BODY = {"center_px": [322.0, 242.0], "radius_px": [62.0, 210.0], "forward_deg": 90.0}


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    os.environ.pop("RETRACE_CONFIG", None)
    folder: Path = tmp_path_factory.mktemp("camera-api")
    settings = Settings(
        hardware="sim",
        routes_db=folder / "routes_db",
        camera=CameraSettings(camera_file=folder / "camera.toml"),
        server=ServerSettings(allowed_hosts=[TEST_CLIENT_HOST]),
    )
    with TestClient(create_app(settings)) as test_client:
        yield test_client


def _runtime(client: TestClient) -> Any:
    return client.app.state.runtime  # type: ignore[attr-defined]


def test_camera_info_frame_and_panorama(client: TestClient) -> None:
    info = client.get("/api/camera").json()
    assert info["camera"]["center_px"] == [322.0, 242.0]
    assert info["camera_file"].endswith("camera.toml") and info["frame_shape"] == [480, 640]
    frame = client.get("/api/camera/frame.jpg")
    assert frame.status_code == 200 and frame.headers["content-type"] == "image/jpeg"
    image = cv2.imdecode(np.frombuffer(frame.content, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (480, 640, 3)
    pano = client.post("/api/camera/panorama", json={**BODY, "width_px": 180, "height_px": 35})
    assert pano.status_code == 200 and pano.headers["content-type"] == "image/png"
    assert cv2.imdecode(np.frombuffer(pano.content, np.uint8), 0).shape == (35, 180)


@pytest.mark.parametrize(
    "body",
    [
        {**BODY, "colour": True},  # unknown key
        {"center_px": [322.0, 242.0]},  # radius missing
        {**BODY, "radius_px": [100.0, 100.0]},  # no annulus
        {**BODY, "center_px": [1e9, 0.0]},
        {**BODY, "elevation_deg": [20.0, -50.0]},
        {**BODY, "width_px": 100000},
        {**BODY, "bearing_clockwise": "maybe"},
    ],
)
def test_bad_camera_bodies_are_422(client: TestClient, body: dict[str, Any]) -> None:
    for method, url in (("post", "/api/camera/panorama"), ("put", "/api/camera")):
        response = client.request(method, url, json=body)
        assert response.status_code == 422, (url, body, response.text)
        assert response.json()["detail"]


def test_non_finite_and_bad_requests_are_4xx(client: TestClient) -> None:
    raw = '{"center_px": [NaN, 242.0], "radius_px": [62.0, 210.0]}'
    response = client.post(
        "/api/camera/panorama", content=raw, headers={"content-type": "application/json"}
    )
    assert response.status_code == 422
    assert client.post("/api/camera/fit", json={"frames": 0}).status_code == 422
    assert client.post("/api/camera/fit", json={"frames": 2, "every": 1}).status_code == 422
    assert client.post("/api/camera/check", json={"camera": BODY, "turn_deg": 2}).status_code == 422
    assert client.post("/api/camera/check", json={"turn_deg": 30}).status_code == 422


def test_fit_finds_the_simulated_mirror(client: TestClient) -> None:
    fit = client.post("/api/camera/fit", json={"frames": 2, "interval_s": 0.1}).json()
    assert fit["center_px"] == pytest.approx([322.0, 242.0], abs=1.0)
    assert fit["radius_px"] == pytest.approx([53.54, 218.46], abs=2.0)
    assert fit["frames_used"] == 2 and fit["cue"] == "edges"
    assert fit["camera"]["center_px"] == pytest.approx(fit["center_px"], abs=0.01)
    assert fit["camera"]["bearing_clockwise"] is True  # kept from the camera in use


def test_check_by_turning_catches_a_wrong_bearing(client: TestClient) -> None:
    wrong = {**BODY, "bearing_clockwise": False}
    result = client.post("/api/camera/check", json={"camera": wrong, "turn_deg": 25}).json()
    assert result["bearing_ok"] is False and result["corrected"]["bearing_clockwise"] is True
    assert 20 < result["commanded_deg"] < 30
    assert result["measured_deg"] == pytest.approx(-result["commanded_deg"], abs=2.0)
    assert "WRONG" in result["summary"]


def test_saved_camera_unwarps_the_next_frames(client: TestClient) -> None:
    """Forward 90 -> 0 deg: the console's panoramas turn by -90 deg without a restart."""
    runtime = _runtime(client)
    old = runtime.telemetry.get("panorama")
    assert old is not None and runtime.camera_model() == SIM
    assert client.put("/api/camera", json={**BODY, "forward_deg": 0.0}).status_code == 200
    try:
        deadline = time.monotonic() + 5.0
        shift = 0.0
        while time.monotonic() < deadline:
            shift, _ = rotation_shift_deg(old, runtime.telemetry.get("panorama"))
            if abs(shift + 90.0) < 1.0:
                break
            time.sleep(0.05)
        assert shift == pytest.approx(-90.0, abs=1.0)
    finally:
        assert client.put("/api/camera", json=BODY).status_code == 200


def test_save_writes_the_file_and_the_console_uses_it(client: TestClient) -> None:
    runtime = _runtime(client)
    moved = {**BODY, "center_px": [320.5, 243.0], "forward_deg": 80.0}
    saved = client.put("/api/camera", json=moved)
    assert saved.status_code == 200, saved.text
    path = Path(saved.json()["camera_file"])
    model = read_camera_model(path)
    assert model.center_px == (320.5, 243.0) and model.forward_deg == 80.0
    assert runtime.camera_model() == model  # no restart
    assert client.get("/api/camera").json()["camera"]["forward_deg"] == 80.0
    setup = client.app.state.camera_setup  # type: ignore[attr-defined]
    setup.camera_file = None
    try:
        refused = client.put("/api/camera", json=BODY)
        assert refused.status_code == 409 and "camera_file" in refused.json()["detail"]
    finally:
        setup.camera_file = path
    assert client.put("/api/camera", json=BODY).status_code == 200
    assert runtime.camera_model() == SIM
