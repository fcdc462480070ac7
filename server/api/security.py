"""Access control at the edge: token, Origin checks, body-size and request-rate limits.

One pure-ASGI middleware guards every HTTP request and every WebSocket (REST, the page, the
teleop/telemetry sockets and the proxied viser view alike):

* **Token.** Bound to loopback with no token configured, no token is needed. Bound to any
  other address a token is always required (`resolve_token` generates one when none is
  configured). It is accepted from `Authorization: Bearer T`, `X-Retrace-Token: T`, the
  `retrace_token` cookie or a `?token=T` query parameter. A page request carrying a valid
  `?token=` is answered with a redirect that sets the cookie and drops the token from the URL,
  so the page, its sockets and the embedded viser view all authenticate by cookie.
* **Origin.** A WebSocket handshake, or an unsafe HTTP method (POST, PUT, PATCH, DELETE), that
  carries an `Origin` header must come from the console's own origin (same host:port) or from
  `extra_origins`. Browsers always send `Origin` on these, so a foreign page cannot drive the
  robot (cross-site WebSocket hijacking, CSRF, DNS rebinding); non-browser clients send none.
* **Host.** Every request and socket must name an allowed host in its `Host` header (421
  otherwise): the loopback names, the bound address and the configured
  `server.allowed_hosts`; on a wildcard bind (0.0.0.0, ::) also any IP literal and this
  machine's host names. A page on a rebinding domain (a name of the attacker's that now
  resolves to 127.0.0.1) sends its own name as Host and is refused before anything else,
  even where its Origin matches its Host.
* **Limits.** Request bodies over `max_body_bytes` are refused (413), uploads to
  `server.api.limits.UPLOAD_PATHS` over `max_upload_bytes`; each client address gets a
  token bucket for `/api` requests (429 when empty). `POST /api/estop` is never rate-limited
  and never refused for its size (it reads at most `max_body_bytes` of it, after stopping).
  WebSocket message size and rate limits live in the socket handlers (`server.api.limits`).
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import secrets
import socket
import time
from collections.abc import Awaitable, Callable, MutableMapping
from dataclasses import dataclass, field
from http.cookies import SimpleCookie
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit

from server.api.limits import IMPORT_MAX_BYTES, UPLOAD_PATHS, TokenBucket

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

TOKEN_COOKIE = "retrace_token"
TOKEN_HEADER = "x-retrace-token"
UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
RATE_EXEMPT_PATHS = frozenset({"/api/estop", "/api/estop/release"})


@dataclass(frozen=True, slots=True)
class AccessPolicy:
    """What the middleware enforces.

    Attributes
    ----------
    token:
        The access token, or None when none is needed (loopback without a configured token).
    extra_origins:
        Origins (``scheme://host:port``) allowed besides the console's own.
    allowed_hosts:
        Host names (lower case, no port) a request may name in its `Host` header; None
        checks nothing (an app behind a trusted proxy). See `allowed_host_names`.
    allow_ip_hosts:
        Also allow any IP-literal `Host` (a wildcard bind, reached by address).
    max_body_bytes:
        Largest accepted HTTP request body (bytes).
    max_upload_bytes:
        The same for the upload paths (`server.api.limits.UPLOAD_PATHS`).
    api_rate_per_s, api_burst:
        Token bucket per client address for `/api` requests (requests/s, bucket size).
    """

    token: str | None = None
    extra_origins: frozenset[str] = field(default_factory=frozenset)
    allowed_hosts: frozenset[str] | None = None
    allow_ip_hosts: bool = False
    max_body_bytes: int = 64 * 1024
    max_upload_bytes: int = IMPORT_MAX_BYTES
    api_rate_per_s: float = 40.0
    api_burst: int = 80

    def __post_init__(self) -> None:
        if self.token is not None and len(self.token) < 8:
            raise ValueError("the access token must be at least 8 characters long")
        if self.max_body_bytes <= 0 or self.api_rate_per_s <= 0 or self.api_burst <= 0:
            raise ValueError("max_body_bytes, api_rate_per_s and api_burst must be positive")


WILDCARD_BINDS = frozenset({"0.0.0.0", "::", ""})


def allowed_host_names(
    bind_host: str, configured: tuple[str, ...] | list[str] = ()
) -> frozenset[str]:
    """The `Host` names allowed for a console bound to `bind_host`: the loopback names, the
    bound address, the `configured` names, and on a wildcard bind this machine's names."""
    names = {"127.0.0.1", "localhost", "::1", bind_host.strip("[]").lower()}
    names.update(name.strip().lower() for name in configured if name.strip())
    if bind_host in WILDCARD_BINDS:
        with contextlib.suppress(OSError):
            names.update({socket.gethostname().lower(), socket.getfqdn().lower()})
    names.discard("")
    return frozenset(names)


def host_allowed(host_header: str, policy: AccessPolicy) -> bool:
    """True when the `Host` header (``name[:port]``, ``[v6]:port``) names an allowed host."""
    if policy.allowed_hosts is None:
        return True
    name = _host_name(host_header)
    if not name:
        return False
    if name in policy.allowed_hosts:
        return True
    try:
        address = ipaddress.ip_address(name)
    except ValueError:
        return False
    return policy.allow_ip_hosts or address.is_loopback


def _host_name(host_header: str) -> str:
    value = host_header.strip().lower()
    if value.startswith("["):
        return value[1 : value.find("]")] if "]" in value else ""
    return value.rsplit(":", 1)[0] if value.count(":") == 1 else value


def resolve_token(host: str, configured: str | None, *, loopback: bool) -> tuple[str | None, bool]:
    """The token to enforce and whether it was generated now.

    Loopback without a configured token needs none; any other bind address gets the
    configured token or a fresh random one (returned with `generated=True` so the caller can
    print it).
    """
    if configured:
        return configured, False
    if loopback:
        return None, False
    del host
    return secrets.token_urlsafe(24), True


def _headers(scope: Scope) -> dict[str, str]:
    out: dict[str, str] = {}
    for raw_name, raw_value in scope.get("headers", []):
        name = raw_name.decode("latin-1").lower()
        value = raw_value.decode("latin-1")
        out[name] = f"{out[name]}; {value}" if name == "cookie" and name in out else value
    return out


def _presented_tokens(scope: Scope, headers: dict[str, str]) -> tuple[list[str], str | None]:
    """Tokens the request presents, and the one from the query string (if any)."""
    found: list[str] = []
    auth = headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        found.append(auth[7:].strip())
    if TOKEN_HEADER in headers:
        found.append(headers[TOKEN_HEADER].strip())
    if "cookie" in headers:
        cookie: SimpleCookie = SimpleCookie()
        try:
            cookie.load(headers["cookie"])
        except Exception:  # a malformed cookie header is simply no token
            cookie = SimpleCookie()
        if TOKEN_COOKIE in cookie:
            found.append(cookie[TOKEN_COOKIE].value)
    query_token = None
    for key, value in parse_qsl(scope.get("query_string", b"").decode("latin-1")):
        if key == "token":
            query_token = value
            found.append(value)
    return found, query_token


def _token_ok(expected: str, presented: list[str]) -> bool:
    ok = False
    for candidate in presented:
        ok |= secrets.compare_digest(candidate.encode(), expected.encode())
    return ok


def origin_allowed(origin: str, host_header: str, scheme: str, extra: frozenset[str]) -> bool:
    """True when `origin` is the console's own origin (same host:port) or listed in `extra`."""
    if origin in extra:
        return True
    parts = urlsplit(origin)
    if not parts.scheme or not parts.netloc:
        return False
    own_schemes = {"http", "ws"} if scheme in ("http", "ws") else {"https", "wss"}
    return parts.scheme in own_schemes and parts.netloc.lower() == host_header.lower()


class SecurityMiddleware:
    """ASGI middleware enforcing an `AccessPolicy` (see the module docstring)."""

    def __init__(self, app: ASGIApp, policy: AccessPolicy) -> None:
        self.app = app
        self.policy = policy
        self._buckets: dict[str, TokenBucket] = {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope.get("type")
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = _headers(scope)
        path: str = scope.get("path", "")
        method: str = scope.get("method", "GET") if kind == "http" else "GET"

        if not host_allowed(headers.get("host", ""), self.policy):
            await self._refuse(kind, send, 421, "unknown Host: not one of the console's names")
            return

        origin = headers.get("origin")
        needs_origin = kind == "websocket" or method in UNSAFE_METHODS
        if (
            needs_origin
            and origin is not None
            and origin != "null"
            and not origin_allowed(
                origin,
                headers.get("host", ""),
                scope.get("scheme", "http"),
                self.policy.extra_origins,
            )
        ):
            await self._refuse(kind, send, 403, "cross-origin request refused")
            return
        if needs_origin and origin == "null":
            await self._refuse(kind, send, 403, "opaque origin refused")
            return

        if self.policy.token is not None:
            presented, query_token = _presented_tokens(scope, headers)
            if not _token_ok(self.policy.token, presented):
                wants_html = "text/html" in headers.get("accept", "")
                await self._refuse(kind, send, 401, "access token required", html=wants_html)
                return
            if kind == "http" and method == "GET" and query_token is not None:
                await self._redirect_setting_cookie(scope, send, self.policy.token)
                return

        if kind == "http" and path.startswith("/api") and path not in RATE_EXEMPT_PATHS:
            client = scope.get("client") or ("?", 0)
            bucket = self._buckets.get(client[0])
            if bucket is None:
                if len(self._buckets) > 1024:
                    self._buckets.clear()
                bucket = TokenBucket(self.policy.api_rate_per_s, self.policy.api_burst)
                self._buckets[client[0]] = bucket
            if not bucket.take(time.monotonic()):
                await self._refuse(kind, send, 429, "too many requests")
                return

        if kind == "http":
            length = headers.get("content-length")
            limit = (
                self.policy.max_upload_bytes if path in UPLOAD_PATHS else self.policy.max_body_bytes
            )
            if (
                length is not None
                and path not in RATE_EXEMPT_PATHS  # an E-STOP stops with any body
                and (not length.isdigit() or int(length) > limit)
            ):
                await self._refuse(kind, send, 413, "request body too large")
                return
            started = False

            async def tracking_send(message: Message) -> None:
                nonlocal started
                started = started or message.get("type") == "http.response.start"
                await send(message)

            try:
                await self.app(scope, self._limited_receive(receive, limit), tracking_send)
            except _BodyTooLarge:
                if not started:
                    await self._refuse(kind, send, 413, "request body too large")
            return
        await self.app(scope, receive, send)

    def _limited_receive(self, receive: Receive, limit: int) -> Receive:
        seen = 0

        async def wrapped() -> Message:
            nonlocal seen
            message = await receive()
            if message.get("type") == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise _BodyTooLarge
            return message

        return wrapped

    @staticmethod
    async def _refuse(
        kind: str, send: Send, status: int, detail: str, *, html: bool = False
    ) -> None:
        if kind == "websocket":
            # Closing before accepting makes the server answer the handshake with HTTP 403.
            await send({"type": "websocket.close", "code": 1008, "reason": detail})
            return
        if html:
            body = _LOGIN_PAGE.encode()
            content_type = b"text/html; charset=utf-8"
        else:
            body = json.dumps({"detail": detail}).encode()
            content_type = b"application/json"
        await send(
            {
                "type": "http.response.start",
                "status": status,
                "headers": [
                    (b"content-type", content_type),
                    (b"content-length", str(len(body)).encode()),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})

    @staticmethod
    async def _redirect_setting_cookie(scope: Scope, send: Send, token: str) -> None:
        query = [
            (k, v)
            for k, v in parse_qsl(scope.get("query_string", b"").decode("latin-1"))
            if k != "token"
        ]
        location = scope.get("root_path", "") + scope.get("path", "/")
        if query:
            location += "?" + urlencode(query)
        cookie = f"{TOKEN_COOKIE}={token}; Path=/; HttpOnly; SameSite=Strict"
        await send(
            {
                "type": "http.response.start",
                "status": 303,
                "headers": [
                    (b"location", location.encode("latin-1")),
                    (b"set-cookie", cookie.encode("latin-1")),
                    (b"content-length", b"0"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": b""})


class _BodyTooLarge(Exception):
    """Raised inside the app's receive when a streamed body exceeds the limit."""


_LOGIN_PAGE = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>Retrace: access token</title></head>
<body style="font-family:system-ui;background:#111;color:#eee;padding:2em">
<h1>Retrace console</h1><p>This console is bound to a network address and needs its access
token (printed by <code>retrace serve</code> at start).</p>
<form method="get"><label>Access token <input name="token" type="password" autofocus></label>
<button type="submit">Open console</button></form></body></html>"""
