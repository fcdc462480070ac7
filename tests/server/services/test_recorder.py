"""BackgroundWriter: ordered, flushable, never raises into the caller."""

from __future__ import annotations

import threading
import time

from server.services.recorder import BackgroundWriter


def test_writes_run_in_order_and_flush_waits() -> None:
    writer = BackgroundWriter()
    writer.start()
    out: list[int] = []
    gate = threading.Event()
    writer.submit(gate.wait, 5.0)
    for i in range(50):
        writer.submit(out.append, i)
    assert out == []  # the writer is busy; the caller was not blocked
    gate.set()
    assert writer.flush(5.0)
    assert out == list(range(50)) and writer.written == 51
    writer.close()


def test_a_failing_write_is_counted_not_raised() -> None:
    writer = BackgroundWriter()
    writer.start()

    def boom() -> None:
        raise OSError("disk full")

    writer.submit(boom)
    done: list[int] = []
    writer.submit(done.append, 1)
    assert writer.flush(5.0)
    assert writer.failed == 1 and writer.last_error == "OSError: disk full" and done == [1]
    writer.close()


def test_not_started_runs_inline() -> None:
    writer = BackgroundWriter()
    out: list[int] = []
    writer.submit(out.append, 3)
    assert out == [3] and writer.flush()


def test_close_finishes_a_long_queue_while_writes_progress() -> None:
    """A queue that takes longer than the stall timeout to drain is still written in full
    (a long recorded run's samples, then its final record)."""
    writer = BackgroundWriter()
    writer.start()
    out: list[int] = []

    def slow_append(i: int) -> None:
        time.sleep(0.03)
        out.append(i)

    for i in range(40):  # ~1.2 s of writes against a 0.3 s stall timeout
        writer.submit(slow_append, i)
    assert writer.close(stall_timeout_s=0.3)
    assert out == list(range(40)) and writer.abandoned == 0
    writer.submit(out.append, 99)  # after close: inline
    assert out[-1] == 99


def test_close_gives_up_on_a_hung_write_and_counts_what_is_left() -> None:
    writer = BackgroundWriter()
    writer.start()
    gate = threading.Event()
    writer.submit(gate.wait, 10.0)
    out: list[int] = []
    for i in range(5):
        writer.submit(out.append, i)
    t0 = time.monotonic()
    assert not writer.close(stall_timeout_s=0.3)
    assert time.monotonic() - t0 < 3.0
    assert writer.abandoned >= 5 and out == []
    gate.set()


def test_flush_waits_for_a_long_queue_while_writes_progress() -> None:
    """The end of a run flushes before computing its metrics from the store."""
    writer = BackgroundWriter()
    writer.start()
    out: list[int] = []
    for i in range(30):
        writer.submit(lambda i=i: (time.sleep(0.03), out.append(i)))
    assert writer.flush(stall_timeout_s=0.3)
    assert out == list(range(30))
    writer.close()
