"""In-process telemetry: latest value per topic, many subscribers, never blocks the publisher.

The control loop publishes; the WebSocket fan-out and the viser view subscribe. `publish`
never raises into its caller (conventions section 12: telemetry can never break control):
any failure is logged and counted in `Telemetry.errors`.

The services publish typed records (`server.services.topics`, one per topic, through
`publish_message`), each stored as its one payload shape:

- ``"status"``: `RuntimeStatus` as a dict (`dataclasses.asdict`-like, robot state nested).
- ``"pose"``: ``{"t_s", "odom": {"x_m","y_m","theta_rad"}, "truth": {...} | None}``.
- ``"nav"``: ``{"t_s", "run_id", "progress", "distance_m", "localisation_ok", "command":
  {"v_mps","omega_radps"}, "diagnostics": dict}`` (diagnostics: the navigator's, JSON-friendly).
- ``"panorama"``: the current unwarped panorama, `(H, W) uint8` numpy array.
- ``"references"``: ``{"a": (H, W) uint8, "b": (H, W) uint8, "index_a": int, "index_b": int}``.
- ``"teach"``: `TeachProgress` as a dict.
- ``"run"``: `RunInfo` as a dict (while running and when finished).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections.abc import Callable, Iterable
from types import TracebackType
from typing import Any, Protocol, Self

log = logging.getLogger(__name__)

TOPICS: tuple[str, ...] = ("status", "pose", "nav", "panorama", "references", "teach", "run")


class TopicMessage(Protocol):
    """A typed telemetry record: its topic name and its payload (what subscribers get)."""

    @property
    def topic(self) -> str: ...

    def payload(self) -> Any: ...


class Subscription:
    """One subscriber's view: which topics changed since it last looked.

    Use `latest()` to poll without blocking, `wait_sync(timeout_s)` from a thread or
    `await wait(timeout_s)` from asyncio. Each returns ``{topic: value}`` for the topics that
    were published since the previous call (only the newest value of each).
    """

    def __init__(self, telemetry: Telemetry, topics: frozenset[str] | None) -> None:
        self._telemetry = telemetry
        self.topics = topics
        self._seen: dict[str, int] = {}
        self._event = threading.Event()
        self._async_waiters: list[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = []
        self._lock = threading.Lock()
        self.closed = False

    def wants(self, topic: str) -> bool:
        return self.topics is None or topic in self.topics

    def latest(self) -> dict[str, Any]:
        """Topics changed since the last call, newest value each (possibly empty)."""
        self._event.clear()
        return self._telemetry._changed_since(self._seen, self.topics)

    def wait_sync(self, timeout_s: float | None = None) -> dict[str, Any]:
        """Block until something changes (or `timeout_s`), then as `latest()`."""
        changed = self.latest()
        if changed or self.closed:
            return changed
        self._event.wait(timeout_s)
        return self.latest()

    async def wait(self, timeout_s: float | None = None) -> dict[str, Any]:
        """Await until something changes (or `timeout_s`), then as `latest()`."""
        changed = self.latest()
        if changed or self.closed:
            return changed
        loop = asyncio.get_running_loop()
        event = asyncio.Event()
        with self._lock:
            self._async_waiters.append((loop, event))
        try:
            # Re-check after registering: a publish may have slipped in between.
            changed = self.latest()
            if changed:
                return changed
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(event.wait(), timeout_s)
            return self.latest()
        finally:
            with self._lock:
                self._async_waiters = [w for w in self._async_waiters if w[1] is not event]

    def close(self) -> None:
        """Stop receiving; wakes any waiter."""
        self.closed = True
        self._telemetry._unsubscribe(self)
        self._notify()

    def _notify(self) -> None:
        self._event.set()
        with self._lock:
            waiters = list(self._async_waiters)
        for loop, event in waiters:
            with contextlib.suppress(RuntimeError):  # loop closed: the waiter is gone
                loop.call_soon_threadsafe(event.set)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class Telemetry:
    """Latest-value-per-topic publish/subscribe, safe across threads and asyncio."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._values: dict[str, Any] = {}
        self._versions: dict[str, int] = {}
        self._subs: list[Subscription] = []
        self.errors = 0

    def publish(self, topic: str, value: Any) -> None:
        """Store `value` as the newest on `topic` and wake subscribers. Never raises."""
        try:
            with self._lock:
                self._values[topic] = value
                self._versions[topic] = self._versions.get(topic, 0) + 1
                subs = [s for s in self._subs if s.wants(topic)]
            for sub in subs:
                sub._notify()
        except Exception:  # pragma: no cover - defensive: never break the control loop
            self.errors += 1
            log.exception("telemetry publish on %r failed", topic)

    def publish_message(self, build: Callable[[], TopicMessage]) -> None:
        """Build a record and publish its payload on its topic. Never raises: a record that
        cannot be built is counted in `errors` (telemetry can never break control)."""
        try:
            message = build()
            topic, payload = message.topic, message.payload()
        except Exception:
            self.errors += 1
            log.debug("telemetry record failed", exc_info=True)
            return
        self.publish(topic, payload)

    def get(self, topic: str, default: Any = None) -> Any:
        """The newest value on `topic`, or `default` if nothing was published."""
        with self._lock:
            return self._values.get(topic, default)

    def snapshot(self, topics: Iterable[str] | None = None) -> dict[str, Any]:
        """Newest value of every (or the named) published topic."""
        with self._lock:
            if topics is None:
                return dict(self._values)
            return {t: self._values[t] for t in topics if t in self._values}

    def subscribe(self, topics: Iterable[str] | None = None) -> Subscription:
        """A new subscription (all topics, or only `topics`); already-published values count
        as changed, so the first `latest()` returns the current state."""
        sub = Subscription(self, None if topics is None else frozenset(topics))
        with self._lock:
            self._subs.append(sub)
        return sub

    def _unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            self._subs = [s for s in self._subs if s is not sub]

    def _changed_since(self, seen: dict[str, int], topics: frozenset[str] | None) -> dict[str, Any]:
        out: dict[str, Any] = {}
        with self._lock:
            for topic, version in self._versions.items():
                if topics is not None and topic not in topics:
                    continue
                if seen.get(topic) != version:
                    seen[topic] = version
                    out[topic] = self._values[topic]
        return out
