"""The app factory serves the status endpoint and the operator page."""

from __future__ import annotations

from fastapi.testclient import TestClient

from server import __version__
from server.app import create_app
from server.config import Settings


def test_status_reports_version_hardware_mode_and_uptime(settings: Settings) -> None:
    with TestClient(create_app(settings)) as client:
        response = client.get("/api/status")
    assert response.status_code == 200
    body = response.json()
    assert body["version"] == __version__
    assert body["hardware"] == "sim"
    assert body["mode"] == "idle"
    assert body["uptime_s"] >= 0.0
    assert "last_stop_reason" in body


def test_page_is_served_at_the_root(settings: Settings) -> None:
    with TestClient(create_app(settings)) as client:
        response = client.get("/")
    assert response.status_code == 200
    assert "Retrace" in response.text
    assert "app.js" in response.text
