"""`WS /ws/teleop` (drive by hand) and `WS /ws/telemetry` (live state for the page).

Teleop protocol (JSON text frames):

* client -> server, ~20 Hz while a dead-man is held: ``{"v": m/s, "w": rad/s, "seq": int,
  "deadman": bool}`` (`seq` and `deadman` optional). Values are clamped to the runtime's teleop
  limits; ``deadman: false`` means stop.
* server -> client: ``{"type": "hello", "client_id", "limits"}`` on connect, then
  ``{"type": "ack", "seq", "v", "w"}`` per command, ``{"type": "error", "detail"}`` for a
  refused or malformed command, ``{"type": "busy", "holder"}`` followed by close code 4409
  when another operator holds teleop.
* Stops: 0.5 s without a message stops the robot (here and, independently, in the
  runtime's own watchdog); closing the socket stops it at once; so does an oversized
  message (close 1009) or exceeding the rate limit (close 1008).

One operator at a time: the first socket holds teleop until it closes.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import logging
import math
import re
import time
from typing import Any

from fastapi import APIRouter, WebSocket
from pydantic import ValidationError
from starlette.websockets import WebSocketDisconnect, WebSocketState

from server.api.limits import (
    TELEMETRY_MAX_MESSAGE_BYTES,
    TELEMETRY_RATE_PER_S,
    TELEOP_BURST,
    TELEOP_MAX_MESSAGE_BYTES,
    TELEOP_RATE_PER_S,
    TokenBucket,
)
from server.api.schemas import TeleopCommand, TeleopReply, _jsonable
from server.services.errors import ServiceError

log = logging.getLogger(__name__)
router = APIRouter(tags=["websockets"])

#: Silence after which the API itself commands zero (the runtime's watchdog does too), s.
DEADMAN_S = 0.5
#: Close code sent to a second operator while teleop is held.
CLOSE_BUSY = 4409
#: Telemetry push rate to each page (Hz).
TELEMETRY_HZ = 10.0
TELEMETRY_TOPICS = ("status", "pose", "nav", "teach", "run")

_ids = itertools.count(1)
_NAME_OK = re.compile(r"[^A-Za-z0-9 _.\-]")


class TeleopArbiter:
    """Who holds teleop (one socket at a time). Used only from the event loop."""

    def __init__(self) -> None:
        self.holder: str | None = None

    def acquire(self, client_id: str) -> bool:
        if self.holder is None:
            self.holder = client_id
        return self.holder == client_id

    def release(self, client_id: str) -> None:
        if self.holder == client_id:
            self.holder = None


def _client_id(websocket: WebSocket) -> str:
    name = _NAME_OK.sub("", websocket.query_params.get("name", "operator"))[:32] or "operator"
    host = websocket.client.host if websocket.client is not None else "?"
    return f"{name}@{host}#{next(_ids)}"


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


@router.websocket("/ws/teleop")
async def teleop_socket(websocket: WebSocket) -> None:
    """Drive by hand (see the module docstring for the protocol)."""
    state = websocket.app.state
    runtime = getattr(state, "runtime", None)
    await websocket.accept()
    if runtime is None:
        await websocket.close(code=1013, reason="runtime not running")
        return
    arbiter: TeleopArbiter = state.teleop_arbiter
    client_id = _client_id(websocket)
    if not arbiter.acquire(client_id):
        await _send(websocket, TeleopReply(type="busy", holder=arbiter.holder))
        await websocket.close(code=CLOSE_BUSY, reason=f"teleop held by {arbiter.holder}")
        return
    v_max = float(runtime.params.max_teleop_mps)
    w_max = float(runtime.params.max_teleop_radps)
    bucket = TokenBucket(TELEOP_RATE_PER_S, TELEOP_BURST)
    last_seq = -math.inf
    moving = False
    try:
        await _send(
            websocket,
            TeleopReply(
                type="hello",
                client_id=client_id,
                holder=client_id,
                limits={"v_mps": v_max, "w_radps": w_max, "deadman_s": DEADMAN_S},
            ),
        )
        while True:
            try:
                message = await asyncio.wait_for(websocket.receive(), timeout=DEADMAN_S)
            except TimeoutError:
                if moving:
                    await _zero(runtime, client_id)
                    moving = False
                continue
            if message["type"] == "websocket.disconnect":
                return
            raw = message.get("text")
            if raw is None:
                raw = (message.get("bytes") or b"").decode("utf-8", "replace")
            if len(raw) > TELEOP_MAX_MESSAGE_BYTES:
                await websocket.close(code=1009, reason="message too large")
                return
            if not bucket.take(time.monotonic()):
                await websocket.close(code=1008, reason="message rate limit exceeded")
                return
            try:
                command = TeleopCommand.model_validate_json(raw)
            except ValidationError as error:
                if moving:
                    await _zero(runtime, client_id)
                    moving = False
                detail = "; ".join(e["msg"] for e in error.errors()[:3])
                await _send(websocket, TeleopReply(type="error", detail=f"bad command: {detail}"))
                continue
            if command.seq is not None:
                if command.seq <= last_seq:
                    continue
                last_seq = command.seq
            v_lim = min(v_max, float(runtime.status().speed_limit_mps))
            v = _clamp(command.v, v_lim) if command.deadman else 0.0
            w = _clamp(command.w, w_max) if command.deadman else 0.0
            try:
                await asyncio.to_thread(runtime.teleop_command, client_id, v, w)
            except ServiceError as error:
                moving = False
                await _send(
                    websocket, TeleopReply(type="error", seq=command.seq, detail=str(error))
                )
                continue
            moving = v != 0.0 or w != 0.0
            await _send(websocket, TeleopReply(type="ack", seq=command.seq, v=v, w=w))
    except WebSocketDisconnect:
        pass
    finally:
        arbiter.release(client_id)
        try:
            await asyncio.to_thread(runtime.teleop_release, client_id)
        except Exception:  # the runtime's watchdog still stops the robot
            log.exception("teleop release for %s failed", client_id)
        if websocket.client_state == WebSocketState.CONNECTED:
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                await websocket.close()


async def _zero(runtime: Any, client_id: str) -> None:
    """Command zero velocity for `client_id`; a refusal (e.g. a run started) is fine."""
    with contextlib.suppress(ServiceError):
        await asyncio.to_thread(runtime.teleop_command, client_id, 0.0, 0.0)


async def _send(websocket: WebSocket, reply: TeleopReply) -> None:
    await websocket.send_text(reply.model_dump_json(exclude_none=True))


def telemetry_message(changed: dict[str, Any]) -> dict[str, Any]:
    """The JSON pushed to pages for the changed topics: scalars only, images left out."""
    out: dict[str, Any] = {"type": "telemetry"}
    for topic in TELEMETRY_TOPICS:
        if topic not in changed:
            continue
        value = _plain(changed[topic])
        if topic == "nav" and isinstance(value, dict):
            value = {k: v for k, v in value.items() if k != "diagnostics"}
            value["diagnostics"] = _scalars(changed[topic].get("diagnostics"))
        out[topic] = _jsonable(value)
    return out


def _scalars(obj: Any) -> dict[str, Any]:
    """The scalar fields (numbers, bools, short strings) of a dict or dataclass."""
    import dataclasses

    if obj is None:
        return {}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        items = [(f.name, getattr(obj, f.name)) for f in dataclasses.fields(obj)]
    elif isinstance(obj, dict):
        items = list(obj.items())
    else:
        return {}
    out: dict[str, Any] = {}
    for key, val in items:
        if hasattr(val, "item") and getattr(val, "ndim", 1) == 0:
            val = val.item()
        if isinstance(val, bool | int | float) or (isinstance(val, str) and len(val) < 200):
            out[str(key)] = val
    return out


def _plain(value: Any) -> Any:
    """Dataclasses to dicts (the services publish dicts, but be lenient)."""
    import dataclasses

    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _scalars(value)
    return value


@router.websocket("/ws/telemetry")
async def telemetry_socket(websocket: WebSocket) -> None:
    """Push pose, mode, run progress and localisation diagnostics at up to 10 Hz."""
    runtime = getattr(websocket.app.state, "runtime", None)
    await websocket.accept()
    if runtime is None:
        await websocket.close(code=1013, reason="runtime not running")
        return
    sub = runtime.telemetry.subscribe(TELEMETRY_TOPICS)
    bucket = TokenBucket(TELEMETRY_RATE_PER_S, 10)

    async def read_client() -> None:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            size = len(message.get("text") or message.get("bytes") or "")
            if size > TELEMETRY_MAX_MESSAGE_BYTES or not bucket.take(time.monotonic()):
                await websocket.close(code=1008, reason="telemetry is push-only")
                return

    reader = asyncio.create_task(read_client())
    period = 1.0 / TELEMETRY_HZ
    try:
        while not reader.done():
            t0 = time.monotonic()
            changed = await sub.wait(timeout_s=1.0)
            if reader.done():
                break
            if changed:
                text = json.dumps(telemetry_message(changed), allow_nan=False, default=str)
                await websocket.send_text(text)
            await asyncio.sleep(max(0.0, period - (time.monotonic() - t0)))
    except (WebSocketDisconnect, RuntimeError):
        pass
    except ValueError:
        log.exception("telemetry message not serialisable")
    finally:
        sub.close()
        reader.cancel()
        with contextlib.suppress(Exception, asyncio.CancelledError):
            await reader
        if websocket.client_state == WebSocketState.CONNECTED:
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                await websocket.close()
