"""The security middleware: token, Origin, body-size and rate limits (real ASGI stack)."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi import FastAPI, WebSocket
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server.api.limits import TokenBucket
from server.api.security import (
    TOKEN_COOKIE,
    AccessPolicy,
    SecurityMiddleware,
    allowed_host_names,
    host_allowed,
    origin_allowed,
    resolve_token,
)

TOKEN = "s3cret-token-123"


def _app(policy: AccessPolicy) -> FastAPI:
    app = FastAPI()

    @app.get("/api/ping")
    def ping() -> dict[str, str]:
        return {"pong": "yes"}

    @app.post("/api/echo")
    def echo(body: dict[str, str]) -> dict[str, str]:
        return body

    @app.post("/api/estop")
    def estop() -> dict[str, str]:
        return {"detail": "stopped"}

    @app.get("/page")
    def page() -> dict[str, str]:
        return {"page": "yes"}

    @app.websocket("/ws")
    async def ws(websocket: WebSocket) -> None:
        await websocket.accept()
        await websocket.send_text("hi")
        await websocket.close()

    app.add_middleware(SecurityMiddleware, policy=policy)
    return app


def test_loopback_without_configured_token_needs_none_and_other_hosts_get_one() -> None:
    assert resolve_token("127.0.0.1", None, loopback=True) == (None, False)
    assert resolve_token("127.0.0.1", "configured-token", loopback=True) == (
        "configured-token",
        False,
    )
    token, generated = resolve_token("0.0.0.0", None, loopback=False)
    assert generated and token is not None and len(token) >= 24
    other, _ = resolve_token("0.0.0.0", None, loopback=False)
    assert other != token


def test_requests_without_the_token_are_refused() -> None:
    client = TestClient(_app(AccessPolicy(token=TOKEN)))
    assert client.get("/api/ping").status_code == 401
    assert (
        client.get("/api/ping", headers={"Authorization": "Bearer wrong-token"}).status_code == 401
    )
    assert client.post("/api/estop").status_code == 401
    assert client.get("/page", headers={"Accept": "text/html"}).status_code == 401
    assert "access token" in client.get("/page", headers={"Accept": "text/html"}).text
    with pytest.raises(WebSocketDisconnect), client.websocket_connect("/ws"):
        pass


@pytest.mark.parametrize(
    "how",
    ["bearer", "header", "cookie", "query"],
)
def test_each_way_of_presenting_the_token_is_accepted(how: str) -> None:
    client = TestClient(_app(AccessPolicy(token=TOKEN)), follow_redirects=False)
    headers: dict[str, str] = {}
    url = "/api/ping"
    if how == "bearer":
        headers["Authorization"] = f"Bearer {TOKEN}"
    elif how == "header":
        headers["X-Retrace-Token"] = TOKEN
    elif how == "cookie":
        client.cookies.set(TOKEN_COOKIE, TOKEN)
    else:
        url += f"?token={TOKEN}"
    response = client.get(url, headers=headers)
    if how == "query":  # GET with ?token= -> cookie set, token dropped from the URL
        assert response.status_code == 303
        assert response.headers["location"] == "/api/ping"
        assert f"{TOKEN_COOKIE}={TOKEN}" in response.headers["set-cookie"]
        assert "HttpOnly" in response.headers["set-cookie"]
    else:
        assert response.status_code == 200
        assert response.json() == {"pong": "yes"}


def test_websocket_accepts_token_in_query_or_cookie() -> None:
    client = TestClient(_app(AccessPolicy(token=TOKEN)))
    with client.websocket_connect(f"/ws?token={TOKEN}") as ws:
        assert ws.receive_text() == "hi"
    client.cookies.set(TOKEN_COOKIE, TOKEN)
    with client.websocket_connect("/ws") as ws:
        assert ws.receive_text() == "hi"


def test_cross_origin_websocket_and_post_are_refused_same_origin_allowed() -> None:
    client = TestClient(_app(AccessPolicy()))
    with (
        pytest.raises(WebSocketDisconnect),
        client.websocket_connect("/ws", headers={"Origin": "http://evil.example"}),
    ):
        pass
    with client.websocket_connect("/ws", headers={"Origin": "http://testserver"}) as ws:
        assert ws.receive_text() == "hi"
    refused = client.post("/api/echo", json={"a": "b"}, headers={"Origin": "http://evil.example"})
    assert refused.status_code == 403
    ok = client.post("/api/echo", json={"a": "b"}, headers={"Origin": "http://testserver"})
    assert ok.status_code == 200 and ok.json() == {"a": "b"}
    # no Origin header (curl, scripts): allowed
    assert client.post("/api/echo", json={"a": "b"}).status_code == 200
    # a GET from a foreign page is harmless (read-only) and allowed
    assert client.get("/api/ping", headers={"Origin": "http://evil.example"}).status_code == 200


def test_origin_allowed_compares_scheme_family_and_host_port() -> None:
    assert origin_allowed("http://robot:8000", "robot:8000", "ws", frozenset())
    assert not origin_allowed("http://robot:8001", "robot:8000", "ws", frozenset())
    assert not origin_allowed("https://robot:8000", "robot:8000", "ws", frozenset())
    assert origin_allowed("https://robot:8000", "robot:8000", "wss", frozenset())
    assert origin_allowed(
        "http://ui.lan:3000", "robot:8000", "http", frozenset({"http://ui.lan:3000"})
    )
    assert not origin_allowed("garbage", "robot:8000", "http", frozenset())


def test_oversized_bodies_are_refused() -> None:
    client = TestClient(_app(AccessPolicy(max_body_bytes=100)))
    assert client.post("/api/echo", json={"a": "x" * 200}).status_code == 413
    assert client.post("/api/echo", json={"a": "x" * 10}).status_code == 200


def test_api_rate_limit_returns_429_but_estop_is_never_limited() -> None:
    client = TestClient(_app(AccessPolicy(api_rate_per_s=0.001, api_burst=5)))
    codes = [client.get("/api/ping").status_code for _ in range(8)]
    assert codes[:5] == [200] * 5
    assert codes[5:] == [429] * 3
    assert all(client.post("/api/estop").status_code == 200 for _ in range(20))


def test_token_bucket_refills_at_its_rate() -> None:
    bucket = TokenBucket(rate_per_s=10.0, burst=2)
    assert bucket.take(0.0) and bucket.take(0.0)
    assert not bucket.take(0.0)
    assert not bucket.take(0.05)  # half a token refilled
    assert bucket.take(0.1)
    with pytest.raises(ValueError, match="rate_per_s"):
        TokenBucket(rate_per_s=0.0, burst=1)


def test_short_tokens_are_rejected() -> None:
    with pytest.raises(ValueError, match="at least 8"):
        AccessPolicy(token="short")


def test_allowed_host_names_cover_loopback_the_bind_and_configured_names() -> None:
    loopback = allowed_host_names("127.0.0.1", ["Robot.Local "])
    assert {"127.0.0.1", "localhost", "::1", "robot.local"} <= loopback
    assert "evil.example" not in loopback
    assert "10.0.0.7" in allowed_host_names("10.0.0.7")


@pytest.mark.parametrize(
    ("host", "allowed"),
    [
        ("127.0.0.1:8000", True),
        ("localhost:8000", True),
        ("LOCALHOST", True),
        ("[::1]:8000", True),
        ("127.0.0.2:8000", True),  # loopback addresses are never a rebinding
        ("robot.local:8000", True),  # configured
        ("rebind.attacker.example:8000", False),
        ("localhost.attacker.example", False),
        ("192.168.1.20:8000", False),  # loopback bind: no other address reaches it
        ("", False),
        ("[::1", False),
    ],
)
def test_host_header_allow_list_on_a_loopback_bind(host: str, allowed: bool) -> None:
    policy = AccessPolicy(allowed_hosts=allowed_host_names("127.0.0.1", ["robot.local"]))
    assert host_allowed(host, policy) is allowed


def test_a_wildcard_bind_allows_addresses_but_not_foreign_names() -> None:
    policy = AccessPolicy(
        token=TOKEN, allowed_hosts=allowed_host_names("0.0.0.0"), allow_ip_hosts=True
    )
    assert host_allowed("192.168.1.20:8000", policy)
    assert host_allowed("[fe80::1]:8000", policy)
    assert not host_allowed("rebind.attacker.example:8000", policy)


def test_a_rebinding_host_is_refused_on_rest_and_websockets_even_with_its_own_origin() -> None:
    """DNS rebinding: the attacker's page runs at http://rebind.example:8000, its name now
    resolves to 127.0.0.1, so its Origin matches its Host and only the Host check stops it."""
    policy = AccessPolicy(allowed_hosts=allowed_host_names("127.0.0.1"))
    evil = TestClient(_app(policy), base_url="http://rebind.example:8000")
    same_origin = {"Origin": "http://rebind.example:8000"}
    assert evil.get("/api/ping").status_code == 421
    assert evil.post("/api/echo", json={"a": "b"}, headers=same_origin).status_code == 421
    assert evil.get("/page").status_code == 421
    evil_ws = {**same_origin, "Host": "rebind.example:8000"}  # TestClient's WS default: testserver
    with pytest.raises(WebSocketDisconnect), evil.websocket_connect("/ws", headers=evil_ws):
        pass
    good = TestClient(_app(policy), base_url="http://localhost:8000")
    assert good.get("/api/ping").status_code == 200
    good_ws = {"Origin": "http://localhost:8000", "Host": "localhost:8000"}
    with good.websocket_connect("/ws", headers=good_ws) as ws:
        assert ws.receive_text() == "hi"


def test_the_configured_rate_limit_is_the_consoles(tmp_path: Path) -> None:
    """`server.api_rate_per_s` / `server.api_burst` (the config file) set the console's REST
    token bucket: with a burst of 3 the fourth quick request is a 429; bad values are
    refused at load."""
    from server.app import create_app
    from server.config import ServerSettings, Settings

    settings = Settings(
        hardware="sim", routes_db=tmp_path / "routes_db",
        server=ServerSettings(api_rate_per_s=0.001, api_burst=3),
    )
    with TestClient(create_app(settings, live_view=False), base_url="http://127.0.0.1") as c:
        codes = [c.get("/api/status").status_code for _ in range(5)]
    assert codes == [200, 200, 200, 429, 429]
    for bad in ({"api_rate_per_s": 0.0}, {"api_rate_per_s": float("inf")}, {"api_burst": 0}):
        with pytest.raises(ValueError):
            ServerSettings(**bad)
