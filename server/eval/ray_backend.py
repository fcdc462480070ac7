"""Independent jobs as Ray tasks: the `--backend ray` of `retrace eval`.

`RayJobs.map_jobs` has the interface of `server.eval.parallel.map_jobs`: every item is one
Ray task (one CPU) in a Ray worker process, which builds its own simulator stack and
temporary store exactly as a pool worker does; results reach `on_result` in the driver as
they finish and come back in submission order. A task that raises, or whose worker dies,
is run once more (`TASK_RETRIES`); a second failure goes to `on_error` as the job's own
exception, as in the pool.

`ray_jobs(address=None, num_cpus=N)` starts a private local Ray instance with N CPUs;
``address="HOST:PORT"`` (or ``"ray://HOST:PORT"``, ``"auto"``) joins a running cluster,
whose CPUs then bound the parallelism. `ray` is imported only inside `ray_jobs`: nothing
else needs the ``cluster`` extra.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")

#: The pyproject extra that installs Ray.
RAY_EXTRA = "cluster"
#: Runs of a failed task beyond its first.
TASK_RETRIES = 1
#: Wall seconds to reach a cluster's address before `ray.init` is even tried (`ray.init`
#: itself waits minutes on an address where nothing listens).
CONNECT_TIMEOUT_S = 5.0


class RayBackendError(RuntimeError):
    """The Ray backend cannot be used (the message says why and what to do)."""


class RayNotInstalled(RayBackendError):
    """``import ray`` failed: the ``cluster`` extra is not installed."""


class RayConnectError(RayBackendError):
    """No Ray cluster answers at the given address, or it refused this driver."""


def import_ray() -> Any:
    """The `ray` module, or `RayNotInstalled` naming the extra to install."""
    try:
        import ray
    except ImportError as error:
        raise RayNotInstalled(
            f"the Ray backend needs Ray: install the project with its `{RAY_EXTRA}` extra "
            f"(pip install -e '.[{RAY_EXTRA}]'); {error}"
        ) from error
    return ray


def address_endpoint(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of a cluster address, or None for ``"auto"``.

    Raises
    ------
    ValueError
        Unless `address` is ``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``.
    """
    if address == "auto":
        return None
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    host = host.strip("[]")  # [::1]:6379
    if not (sep and host and port.isdigit() and 0 < int(port) < 65536):
        raise ValueError(f"--address must be HOST:PORT, ray://HOST:PORT or auto, got {address!r}")
    return host, int(port)


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """`RayConnectError` unless something accepts TCP connections at `address`."""
    endpoint = address_endpoint(address)
    if endpoint is None:
        return
    try:
        with socket.create_connection(endpoint, timeout=timeout_s):
            pass
    except OSError as error:
        raise RayConnectError(
            f"cannot connect to the Ray cluster at {address}: {error} "
            f"(is `ray start --head` running there, and is the port open?)"
        ) from error


@contextmanager
def ray_jobs(*, address: str | None, num_cpus: int) -> Iterator[RayJobs]:
    """A Ray session for the jobs of one evaluation; shuts Ray down on leaving.

    Parameters
    ----------
    address : str, optional
        A running cluster (`ray.init(address=...)`); None starts a local instance.
    num_cpus : int
        CPUs of the local instance (ignored with `address`: the cluster's count).
    """
    if num_cpus < 1:
        raise ValueError(f"num_cpus must be >= 1, got {num_cpus}")
    ray = import_ray()
    if address is None:
        # "local": a private instance, whatever RAY_ADDRESS says
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False)
    else:
        check_reachable(address)
        try:
            # the cluster's workers come from other shells: give them this process's BLAS
            # threads (`server.cli` sets one) as a local instance inherits them
            blas = os.environ.get("OPENBLAS_NUM_THREADS")
            env = {"env_vars": {"OPENBLAS_NUM_THREADS": blas}} if blas else None
            ray.init(address=address, runtime_env=env)
        except Exception as error:
            raise RayConnectError(
                f"cannot connect to the Ray cluster at {address}: {error}"
            ) from error
    try:
        yield RayJobs(ray)
    finally:
        ray.shutdown()


class RayJobs:
    """`map_jobs` over the Ray session `ray_jobs` opened (use only inside it)."""

    def __init__(self, ray: Any) -> None:
        self._ray = ray

    @property
    def cpus(self) -> int:
        """CPUs in the Ray cluster (the local instance's `num_cpus`)."""
        return int(self._ray.cluster_resources().get("CPU", 0))

    @property
    def nodes(self) -> int:
        """Live machines in the cluster."""
        return sum(1 for node in self._ray.nodes() if node.get("Alive"))

    def map_jobs(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        *,
        workers: int,
        on_result: Callable[[int, R], None] | None = None,
        on_error: Callable[[int, BaseException], R] | None = None,
    ) -> list[R]:
        """``[fn(item) for item in items]``, one Ray task per item.

        As `server.eval.parallel.map_jobs`, except that `workers` is only checked: the
        cluster's CPUs bound the tasks running at once. A failed task is retried once.
        """
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        ray = self._ray
        remote = ray.remote(num_cpus=1, max_retries=TASK_RETRIES, retry_exceptions=True)(fn)
        results: list[Any] = [None] * len(items)
        pending: dict[Any, int] = {remote.remote(item): i for i, item in enumerate(items)}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    i = pending.pop(ref)
                    try:
                        value = ray.get(ref)
                    except Exception as error:
                        if on_error is None:
                            raise self._cause(error) from error
                        value = on_error(i, self._cause(error))
                    results[i] = value
                    if on_result is not None:
                        on_result(i, value)
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return results

    def _cause(self, error: BaseException) -> BaseException:
        """The job's own exception inside Ray's `RayTaskError` (others as they are: a
        worker that died, a lost object)."""
        cause = getattr(error, "cause", None)
        task_error = self._ray.exceptions.RayTaskError
        if isinstance(error, task_error) and isinstance(cause, BaseException):
            return cause
        return error


__all__ = [
    "RAY_EXTRA",
    "TASK_RETRIES",
    "RayBackendError",
    "RayConnectError",
    "RayJobs",
    "RayNotInstalled",
    "address_endpoint",
    "check_reachable",
    "import_ray",
    "ray_jobs",
]
