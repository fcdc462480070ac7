"""`WS /ws/teleop` (drive by hand) and `WS /ws/telemetry` (live state for the page).

Teleop protocol (JSON text frames); who holds teleop, the clamps and the dead-man live in the
runtime's `TeleopGate` (`server.services.teleop`), this layer only carries messages:

* client -> server, ~20 Hz while a dead-man is held: ``{"v": m/s, "w": rad/s, "seq": int,
  "deadman": bool}`` (`seq` and `deadman` optional); ``deadman: false`` means stop.
  ``{"takeover": true}`` takes teleop from whoever holds it (the page confirms first).
* server -> client: ``{"type": "hello", "client_id", "holder", "estop", "limits"}`` on
  connect; then ``{"type": "ack", "seq", "v", "w"}`` per command (the clamped values sent);
  ``{"type": "busy", "holder"}`` while another client holds teleop (the socket stays open:
  the holder loses the role after `holder_idle_s` of silence, or to a takeover);
  ``{"type": "error", "code", "detail"}`` for a refused (``estop``, ``refused``,
  ``unavailable``) or malformed (``bad_command``) command; ``{"type": "holder", "holder"}``
  after a takeover; ``{"type": "revoked", "holder", "reason"}`` when this client lost the
  role; ``{"type": "estop", "detail"}`` / ``{"type": "estop_released"}`` to every client.
* Stops: `deadman_s` without a command brakes the robot (the runtime's watchdog); closing
  the socket brakes it at once; so does an oversized message (close 1009) or exceeding the
  rate limit (close 1008).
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

from server.api.deps import MaybeRuntimeDep
from server.api.limits import (
    TELEMETRY_MAX_MESSAGE_BYTES,
    TELEMETRY_RATE_PER_S,
    TELEOP_BURST,
    TELEOP_MAX_MESSAGE_BYTES,
    TELEOP_RATE_PER_S,
    TokenBucket,
)
from server.api.schemas import (
    TeleopCommand,
    TeleopErrorCode,
    TeleopReply,
    TeleopTakeover,
    _jsonable,
)
from server.services.command import EstopLatched
from server.services.errors import Conflict, HardwareUnavailable, ServiceError
from server.services.teleop import TeleopBusy

log = logging.getLogger(__name__)
router = APIRouter(tags=["websockets"])

#: Telemetry push rate to each page (Hz).
TELEMETRY_HZ = 10.0
TELEMETRY_TOPICS = ("status", "pose", "nav", "teach", "run")

_ids = itertools.count(1)
_NAME_OK = re.compile(r"[^A-Za-z0-9 _.\-]")


def _client_id(websocket: WebSocket) -> str:
    name = _NAME_OK.sub("", websocket.query_params.get("name", "operator"))[:32] or "operator"
    host = websocket.client.host if websocket.client is not None else "?"
    return f"{name}@{host}#{next(_ids)}"


class _TeleopSender:
    """Serialises sends on one socket: replies from the reader and events pushed by the
    `TeleopGate` from other threads (handed over with `call_soon_threadsafe`)."""

    def __init__(self, websocket: WebSocket) -> None:
        self.websocket = websocket
        self.loop = asyncio.get_running_loop()
        self.events: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
        self._lock = asyncio.Lock()

    def push(self, event: dict[str, Any]) -> None:
        """Thread-safe: queue a gate event for this socket."""
        self.loop.call_soon_threadsafe(self.events.put_nowait, event)

    async def send(self, reply: TeleopReply) -> None:
        async with self._lock:
            await self.websocket.send_text(reply.model_dump_json(exclude_none=True))

    async def forward_events(self) -> None:
        while True:
            event = await self.events.get()
            await self.send(TeleopReply.model_validate(event))


@router.websocket("/ws/teleop")
async def teleop_socket(websocket: WebSocket, runtime: MaybeRuntimeDep) -> None:
    """Drive by hand (see the module docstring for the protocol)."""
    await websocket.accept()
    if runtime is None:
        await websocket.close(code=1013, reason="runtime not running")
        return
    gate = runtime.teleop
    client_id = _client_id(websocket)
    sender = _TeleopSender(websocket)
    unsubscribe = gate.subscribe(client_id, sender.push)
    forwarder = asyncio.create_task(sender.forward_events())
    limits = gate.limits
    try:
        await sender.send(
            TeleopReply(
                type="hello",
                client_id=client_id,
                holder=gate.holder,
                estop=runtime.gate.latched,
                limits={
                    "v_mps": limits.v_mps,
                    "w_radps": limits.w_radps,
                    "deadman_s": limits.deadman_s,
                    "holder_idle_s": limits.holder_idle_s,
                },
            )
        )
        await _teleop_session(websocket, runtime, client_id, sender)
    except WebSocketDisconnect:
        pass
    finally:
        # First, and without awaiting (a cancelled handler must still brake): a few ms of
        # serial write on the event loop is the price of never missing this stop.
        try:
            runtime.teleop_release(client_id)
        except Exception:  # the runtime's watchdog still stops the robot
            log.exception("teleop release for %s failed", client_id)
        unsubscribe()
        forwarder.cancel()
        with contextlib.suppress(Exception, asyncio.CancelledError):
            await forwarder
        if websocket.client_state == WebSocketState.CONNECTED:
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                await websocket.close()


async def _teleop_session(
    websocket: WebSocket, runtime: Any, client_id: str, sender: _TeleopSender
) -> None:
    """Read commands until the client goes away; each gets one reply."""
    bucket = TokenBucket(TELEOP_RATE_PER_S, TELEOP_BURST)
    last_seq = -math.inf
    while True:
        message = await websocket.receive()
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
        if _asks_takeover(raw):
            await _takeover(runtime, client_id, raw, sender)
            continue
        try:
            command = TeleopCommand.model_validate_json(raw)
        except ValidationError as error:
            with contextlib.suppress(ServiceError):  # a garbled message stops the robot
                await asyncio.to_thread(runtime.teleop_command, client_id, 0.0, 0.0)
            detail = "; ".join(e["msg"] for e in error.errors()[:3])
            await sender.send(_error("bad_command", f"bad command: {detail}"))
            continue
        if command.seq is not None:
            if command.seq <= last_seq:
                continue
            last_seq = command.seq
        v, w = (command.v, command.w) if command.deadman else (0.0, 0.0)
        try:
            v, w = await asyncio.to_thread(runtime.teleop_command, client_id, v, w)
        except TeleopBusy as busy:
            await sender.send(TeleopReply(type="busy", seq=command.seq, holder=busy.holder))
            continue
        except ServiceError as error:
            await sender.send(_error(_code_of(error), str(error), seq=command.seq))
            continue
        await sender.send(TeleopReply(type="ack", seq=command.seq, v=v, w=w))


def _asks_takeover(raw: str) -> bool:
    """The message is a JSON object whose `takeover` key is true."""
    try:
        message = json.loads(raw)
    except ValueError:
        return False
    return isinstance(message, dict) and message.get("takeover") is True


async def _takeover(runtime: Any, client_id: str, raw: str, sender: _TeleopSender) -> None:
    try:
        TeleopTakeover.model_validate_json(raw)
    except ValidationError:
        await sender.send(_error("bad_command", 'takeover is {"takeover": true} alone'))
        return
    try:
        await asyncio.to_thread(runtime.teleop.takeover, client_id)
    except ServiceError as error:
        await sender.send(_error(_code_of(error), str(error)))
        return
    await sender.send(TeleopReply(type="holder", holder=client_id))


def _code_of(error: ServiceError) -> TeleopErrorCode:
    if isinstance(error, EstopLatched):
        return "estop"
    if isinstance(error, Conflict):
        return "refused"
    if isinstance(error, HardwareUnavailable):
        return "unavailable"
    return "bad_command"


def _error(code: TeleopErrorCode, detail: str, seq: int | None = None) -> TeleopReply:
    return TeleopReply(type="error", code=code, detail=detail, seq=seq)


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
async def telemetry_socket(websocket: WebSocket, runtime: MaybeRuntimeDep) -> None:
    """Push pose, mode, run progress and localisation diagnostics at up to 10 Hz."""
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
