"""The security middleware: token, Origin, body-size and rate limits (real ASGI stack)."""

from __future__ import annotations

import pytest
from fastapi import FastAPI, WebSocket
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server.api.limits import TokenBucket
from server.api.security import (
    TOKEN_COOKIE,
    AccessPolicy,
    SecurityMiddleware,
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
