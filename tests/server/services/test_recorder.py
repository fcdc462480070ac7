"""BackgroundWriter: ordered, flushable, never raises into the caller."""

from __future__ import annotations

import threading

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
