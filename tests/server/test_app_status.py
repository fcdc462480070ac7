"""The app factory serves the status endpoint and the operator page."""

from __future__ import annotations

import re

from fastapi.testclient import TestClient

from server import __version__
from server.app import WEB_DIR, create_app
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


def _page_scripts(client: TestClient) -> set[str]:
    """Every script the page loads: the `<script src>` of index.html, then each module's
    relative imports and workers, followed transitively (read from the served files)."""
    html = client.get("/").text
    todo = re.findall(r'<script[^>]*\bsrc="([^"]+)"', html)
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        source = client.get("/" + name).text
        todo += re.findall(r'^import\s[^;]*?from\s+"\./([^"]+)"', source, flags=re.M | re.S)
        todo += re.findall(r'import\("\./([^"]+)"\)', source)
        todo += re.findall(r'new Worker\("([^"]+)"\)', source)
    return seen


def test_every_page_script_is_served_as_javascript_and_revalidated(settings: Settings) -> None:
    with TestClient(create_app(settings)) as client:
        scripts = _page_scripts(client)
        responses = {name: client.get("/" + name) for name in sorted(scripts)}
        index = client.get("/")
    # the page is split into modules; each is found through the imports of app.js
    assert {"app.js", "api.js", "util.js", "telemetry.js", "teleop-worker.js"} <= scripts
    assert scripts == {p.name for p in WEB_DIR.glob("*.js")}, "a script in web/ that nothing loads"
    for name, response in responses.items():
        assert response.status_code == 200, name
        assert "javascript" in response.headers["content-type"], name
        assert response.headers["cache-control"] == "no-cache", name
    assert index.headers["cache-control"] == "no-cache"


def test_the_started_console_keeps_its_startup_heap_out_of_full_collections(
    settings: Settings,
) -> None:
    """A full collection holds the GIL while it walks every tracked object: the ~100k built
    at startup made it a pause of every thread (teleop included) of tens of ms."""
    import gc

    with TestClient(create_app(settings, live_view=False)) as client:
        assert client.get("/api/status").status_code == 200
        frozen = gc.get_freeze_count()
        assert frozen > 10_000  # the startup heap (modules, schemas, the simulated world)
        assert frozen > len(gc.get_objects(generation=2))
    assert gc.get_freeze_count() == 0  # unfrozen at shutdown: its cycles are collectable
