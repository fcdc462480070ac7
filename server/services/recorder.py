"""`BackgroundWriter`: store writes in order on one thread, off the control loop.

The control loop hands each teaching frame or run sample to the writer and carries on, so a
slow disk (an fsync, a WAL checkpoint) never stalls steering. Each write is still its own
durable transaction; a crash loses at most the few frames still queued. `flush()` waits
until everything submitted so far is committed (teach_stop and the end of a run call it);
`close()` finishes the whole queue however long it takes, as long as writes keep finishing.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

_STOP = threading.Event()  # the writer thread's last item (identity, never set)


class BackgroundWriter:
    """A single writer thread with a bounded queue.

    Parameters
    ----------
    max_queue:
        Writes waiting at most; when full, `submit` blocks up to `block_s` and then drops
        the write (counted in `dropped`) rather than stall the caller longer.
    """

    def __init__(self, max_queue: int = 1000, block_s: float = 1.0) -> None:
        self._queue: queue.Queue[tuple[Callable[..., Any], tuple[Any, ...]] | threading.Event] = (
            queue.Queue(maxsize=max_queue)
        )
        self._block_s = block_s
        self._thread: threading.Thread | None = None
        self._stopping = False
        self.written = 0
        self.dropped = 0
        self.failed = 0
        self.abandoned = 0
        self.last_error: str | None = None

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="retrace-writer", daemon=True)
            self._thread.start()

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        """Queue `fn(*args)`; runs it inline when the writer is not running."""
        if self._thread is None or self._stopping:
            fn(*args)
            return
        try:
            self._queue.put((fn, args), timeout=self._block_s)
        except queue.Full:
            self.dropped += 1
            log.error("recorder queue full: a write was dropped")

    def flush(self, stall_timeout_s: float = 30.0) -> bool:
        """Wait until every write submitted before this call is done; False once no write
        has finished for `stall_timeout_s` (a long queue that keeps draining is waited for)."""
        if self._thread is None:
            return True
        done = threading.Event()
        try:
            self._queue.put(done, timeout=stall_timeout_s)
        except queue.Full:
            return False
        return self._wait_while_progressing(done, stall_timeout_s)

    def close(self, stall_timeout_s: float = 30.0) -> bool:
        """Finish every queued write, then stop the thread; False if writes were abandoned.

        It waits as long as the writer makes progress (a long run recorded with images can
        queue minutes of writes on a slow disk, and the run's final record comes last): it
        gives up only when no write has finished for `stall_timeout_s` (a hung disk), and
        then logs how many writes were left (`abandoned`).
        """
        thread = self._thread
        if thread is None:
            return True
        if not self.flush(stall_timeout_s):
            self.abandoned = self._queue.qsize()
            log.error(
                "store writer stalled for %.0f s: %d queued writes abandoned",
                stall_timeout_s, self.abandoned,
            )
            self._thread = None
            return False
        self._stopping = True  # from now on submits run inline
        self._queue.put(_STOP)
        thread.join(stall_timeout_s)
        self._thread = None
        return True

    def _wait_while_progressing(self, event: threading.Event, stall_timeout_s: float) -> bool:
        """Wait for `event`; False once no write has finished for `stall_timeout_s`."""
        progress = self.written + self.failed
        last_change = time.monotonic()
        while not event.wait(min(0.5, stall_timeout_s)):
            now = self.written + self.failed
            if now != progress:
                progress, last_change = now, time.monotonic()
            elif time.monotonic() - last_change >= stall_timeout_s:
                return False
        return True

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if isinstance(item, threading.Event):
                item.set()
                continue
            fn, args = item
            try:
                fn(*args)
                self.written += 1
            except Exception as error:  # a failed write must not kill the writer
                self.failed += 1
                self.last_error = f"{type(error).__name__}: {error}"
                log.exception("recorded write failed")
