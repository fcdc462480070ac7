"""The live viser view on the console's own port.

viser has no ASGI app: it runs its own HTTP+WebSocket server, which `server.viz.LiveView`
binds to 127.0.0.1 on an ephemeral port. This module serves viser's single-file client at
`GET /viser/` (gzipped once, cached) and relays `WS /viser` byte-for-byte to the viser server.
The viser client derives its socket URL from its page URL (`/viser/` -> `ws(s)://host/viser`),
so the iframe needs no parameters. The security middleware checks the token and the Origin
of both before they reach this module; here the client's message size and rate are limited.
"""

from __future__ import annotations

import asyncio
import contextlib
import gzip
import logging
import time
from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter, Request, WebSocket
from fastapi.responses import RedirectResponse, Response
from starlette.websockets import WebSocketDisconnect

from server.api.limits import (
    VISER_BURST,
    VISER_MAX_MESSAGE_BYTES,
    VISER_RATE_PER_S,
    TokenBucket,
)

log = logging.getLogger(__name__)
router = APIRouter(tags=["live view"])


@lru_cache(maxsize=1)
def _client_page() -> tuple[bytes, bytes]:
    """viser's client page, raw and gzipped."""
    import viser

    raw = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()
    return raw, gzip.compress(raw, compresslevel=6)


@router.get("/viser", include_in_schema=False)
def viser_redirect() -> RedirectResponse:
    return RedirectResponse("/viser/", status_code=307)


@router.get("/viser/", include_in_schema=False)
def viser_page(request: Request) -> Response:
    """viser's client page (the console's iframe loads it)."""
    raw, packed = _client_page()
    headers = {"Cache-Control": "no-cache", "Vary": "Accept-Encoding"}
    if "gzip" in request.headers.get("accept-encoding", ""):
        headers["Content-Encoding"] = "gzip"
        return Response(packed, media_type="text/html", headers=headers)
    return Response(raw, media_type="text/html", headers=headers)


@router.websocket("/viser")
async def viser_socket(websocket: WebSocket) -> None:
    """Relay the viser client's WebSocket to the local viser server."""
    import websockets

    view = getattr(websocket.app.state, "live_view", None)
    if view is None or view.server is None:
        await websocket.close(code=1013, reason="live view not running")
        return
    offered = list(websocket.scope.get("subprotocols", []))
    try:
        upstream = await websockets.connect(
            f"ws://127.0.0.1:{view.port}",
            subprotocols=offered or None,
            max_size=None,
            compression=None,
            open_timeout=5,
        )
    except (OSError, TimeoutError, websockets.WebSocketException) as error:
        log.warning("viser upstream unreachable: %s", error)
        await websocket.close(code=1013, reason="live view unreachable")
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    bucket = TokenBucket(VISER_RATE_PER_S, VISER_BURST)

    async def client_to_viser() -> None:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            payload: bytes | str = data if data is not None else message.get("text") or ""
            if len(payload) > VISER_MAX_MESSAGE_BYTES:
                await websocket.close(code=1009, reason="message too large")
                return
            if not bucket.take(time.monotonic()):
                await websocket.close(code=1008, reason="message rate limit exceeded")
                return
            await upstream.send(payload)

    async def viser_to_client() -> None:
        async for payload in upstream:
            if isinstance(payload, bytes):
                await websocket.send_bytes(payload)
            else:
                await websocket.send_text(payload)

    tasks = [asyncio.create_task(client_to_viser()), asyncio.create_task(viser_to_client())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(Exception, asyncio.CancelledError):
                await task
        await upstream.close()
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close()
