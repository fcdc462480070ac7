"""`/docs` (and `/redoc`) render the API's operations in Chromium with every off-host request
blocked: their assets are served by the console itself (`server.app._install_offline_docs`)."""

from __future__ import annotations

from typing import Any

import pytest

from tests.web.conftest import LiveConsole

pytestmark = pytest.mark.browser


@pytest.mark.parametrize("path", ["/docs", "/redoc"])
def test_api_docs_render_offline(path: str, browser: Any, console: LiveConsole) -> None:
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    blocked: list[str] = []

    def route(r: Any) -> None:
        if r.request.url.startswith(console.url.rstrip("/")):
            r.continue_()
        else:  # a CDN (or anything else off the console's host): the network is "down"
            blocked.append(r.request.url)
            r.abort()

    context.route("**/*", route)
    page = context.new_page()
    try:
        page.goto(console.url.rstrip("/") + path)
        if path == "/docs":
            page.locator(".opblock").first.wait_for(timeout=30_000)
            assert page.locator(".opblock").count() >= 10
            page.get_by_text("/api/estop", exact=True).first.wait_for(timeout=5_000)
        else:
            page.get_by_text("/api/estop").first.wait_for(timeout=30_000)
        # ReDoc's "powered by" logo is the only off-host request it makes; nothing that the
        # page needs to render may come from off the host
        needed = [u for u in blocked if not u.endswith("/logo-mini.svg")]
        assert not needed, f"{path} tried to load from off the host: {needed[:3]}"
    finally:
        context.close()
