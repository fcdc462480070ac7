"""Run independent jobs in worker processes (one simulator stack per process).

Each job is a picklable callable + argument; results come back in completion order through
`on_result`, and `map_jobs` returns them in submission order. ``workers=1`` runs inline in
this process (simple to debug, and used by tests of the callers). Processes are started with
the "spawn" method: the simulator stack runs threads, which "fork" would copy half-locked.
`JobRunner` is the interface; `server.eval.ray_backend` has the other implementation.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def default_workers() -> int:
    """Usable CPU cores (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


#: How often a worker checks that the process that started it is still alive (s).
PARENT_POLL_S = 1.0


def _exit_with_parent(parent_pid: int) -> None:
    """Worker initializer: leave as soon as the parent process is gone.

    A pool's workers otherwise outlive a parent killed by a signal (SIGTERM, SIGKILL, a
    closed terminal), and finish or hang in their current simulator run for many minutes.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="retrace-parent-watch", daemon=True).start()


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A "spawn" process pool whose workers exit when this process dies."""
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("spawn"),
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )


class JobRunner(Protocol):
    """Runs independent jobs: `map_jobs` (local processes) or `RayJobs.map_jobs` (Ray)."""

    def __call__(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        *,
        workers: int,
        on_result: Callable[[int, R], None] | None = None,
        on_error: Callable[[int, BaseException], R] | None = None,
    ) -> list[R]: ...


def map_jobs(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    workers: int,
    on_result: Callable[[int, R], None] | None = None,
    on_error: Callable[[int, BaseException], R] | None = None,
) -> list[R]:
    """``[fn(item) for item in items]`` over `workers` processes.

    Parameters
    ----------
    fn : callable
        Module-level (picklable) function.
    on_result : callable, optional
        ``on_result(index, result)`` in the parent as each job finishes.
    on_error : callable, optional
        Turns a job's exception into a result; without it the first error is raised after
        the remaining jobs are cancelled.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    results: list[Any] = [None] * len(items)

    def finish(i: int, value: R) -> None:
        results[i] = value
        if on_result is not None:
            on_result(i, value)

    if workers == 1 or len(items) <= 1:
        for i, item in enumerate(items):
            try:
                value = fn(item)
            except Exception as error:
                if on_error is None:
                    raise
                value = on_error(i, error)
            finish(i, value)
        return results
    with worker_pool(min(workers, len(items))) as pool:
        pending: dict[Future[R], int] = {pool.submit(fn, item): i for i, item in enumerate(items)}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    i = pending.pop(future)
                    try:
                        value = future.result()
                    except Exception as error:
                        if on_error is None:
                            raise
                        value = on_error(i, error)
                    finish(i, value)
        except BaseException:
            for future in pending:
                future.cancel()
            raise
    return results
