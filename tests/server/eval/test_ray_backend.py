"""The Ray backend of `retrace eval` (`server.eval.ray_backend`): the same runs as the process
pool for the same seed, a failed task retried once then reported, clear errors.

One local Ray instance (2 CPUs, no dashboard) serves the module; the closed-loop runs repeat
the first 12 m of the plaza world's short route, taught once. Budget: ~30 s on 2 cores.
"""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from server.cli import build_parser, main
from server.commands.eval import options_from_args
from server.eval.closed_loop import StackConfig, TaughtRoute, _run_job, route_head
from server.eval.experiments import quick_matrix
from server.eval.parallel import JobRunner, map_jobs
from server.eval.ray_backend import (
    RayConnectError,
    RayJobs,
    RayNotInstalled,
    address_endpoint,
    import_ray,
    ray_jobs,
)
from server.eval.results import ExperimentResult, failed_result


@pytest.fixture(scope="module")
def ray_session() -> Iterator[RayJobs]:
    with ray_jobs(address=None, num_cpus=2) as jobs:
        yield jobs


# ------------------------------------------------------------------------------ retries


def _flaky(args: tuple[str, int]) -> int:
    """Fails its first `failures` attempts (counted in the file `path`); returns the attempt."""
    path, failures = args
    with open(path, "a") as f:
        f.write("x")
    attempt = len(Path(path).read_text())
    if attempt <= failures:
        raise RuntimeError(f"attempt {attempt} failed")
    return attempt


def test_a_task_failing_once_is_retried_and_twice_is_reported(
    ray_session: RayJobs, tmp_path: Path
) -> None:
    items = [(str(tmp_path / f"job{i}"), failures) for i, failures in enumerate([0, 1, 2])]
    seen: list[int] = []
    out = ray_session.map_jobs(
        _flaky,
        items,
        workers=2,
        on_result=lambda i, _: seen.append(i),
        on_error=lambda i, e: f"{type(e).__name__}: {e}",  # as `run_experiments` reports it
    )
    assert out == [1, 2, "RuntimeError: attempt 2 failed"]  # the job's own error, unwrapped
    assert sorted(seen) == [0, 1, 2]
    assert [len(Path(path).read_text()) for path, _ in items] == [1, 2, 2]  # one retry, no more


def test_without_on_error_the_jobs_own_exception_is_raised(
    ray_session: RayJobs, tmp_path: Path
) -> None:
    with pytest.raises(RuntimeError, match="attempt 2 failed"):
        ray_session.map_jobs(_flaky, [(str(tmp_path / "job"), 5)], workers=1)
    with pytest.raises(ValueError, match="workers"):
        ray_session.map_jobs(_flaky, [], workers=0)
    assert ray_session.cpus == 2 and ray_session.nodes == 1


# ------------------------------------------------------------------------------ same runs

#: Keys of a run's summary entry that the wall clock decides: the time taken, and the tries
#: (a run retried after an infrastructure failure under load, e.g. a driver that did not
#: connect in time, gives the same result on its second attempt).
WALL_KEYS = ("wall_s", "attempts")
WALL_METRICS = ("tick_ms",)


def _comparable(result: ExperimentResult) -> dict[str, Any]:
    doc = result.to_json()
    for key in WALL_KEYS:
        doc.pop(key)
    doc["service_metrics"] = {
        k: v for k, v in doc["service_metrics"].items() if k not in WALL_METRICS
    }
    return doc


@pytest.fixture(scope="module")
def taught(plaza_taught: tuple[StackConfig, TaughtRoute]) -> tuple[StackConfig, TaughtRoute]:
    """The first 12 m of the plaza's short route, taught once (`conftest.plaza_taught`)."""
    return plaza_taught


def _run(
    runner: JobRunner, taught: tuple[StackConfig, TaughtRoute]
) -> tuple[list[ExperimentResult], list[int]]:
    """One condition, both methods, as `run_experiments` submits them."""
    config, route = taught
    jobs = [(config, route, e) for e in quick_matrix()[:2]]
    seen: list[int] = []
    results = runner(
        _run_job,
        jobs,
        workers=2,
        on_result=lambda i, _: seen.append(i),
        on_error=lambda i, e: failed_result(jobs[i][2], f"{type(e).__name__}: {e}"),
    )
    return results, seen


@pytest.mark.slow  # bit for bit under load too: the driver judges the link on simulated time
def test_pool_and_ray_give_the_same_runs_for_a_seed(
    ray_session: RayJobs, taught: tuple[StackConfig, TaughtRoute]
) -> None:
    pool, pool_seen = _run(map_jobs, taught)
    ray, ray_seen = _run(ray_session.map_jobs, taught)
    assert [r.experiment.key for r in pool] == ["quick/01:zk", "quick/01:matsumoto"]
    assert all(r.error is None and r.samples is not None and r.samples.steps > 50 for r in pool)
    for a, b in zip(pool, ray, strict=True):
        assert _comparable(a) == _comparable(b), a.experiment.key
        assert a.trace is not None and b.trace is not None
        for field in ("t_s", "truth_xy", "profile_s_m", "lateral_m", "estimate_s_m"):
            assert np.array_equal(getattr(a.trace, field), getattr(b.trace, field)), field
    assert sorted(pool_seen) == sorted(ray_seen) == [0, 1]  # progress: one call per run


def test_route_head_cuts_a_polyline_at_a_length() -> None:
    square = np.array([(0.0, 0.0), (30.0, 0.0), (30.0, 20.0)])
    assert np.array_equal(route_head(square, 10.0), [(0.0, 0.0), (10.0, 0.0)])
    assert np.allclose(route_head(square, 35.0), [(0, 0), (30, 0), (30, 5)])
    assert route_head(square, 100.0) is square and route_head(square, None) is square
    with pytest.raises(ValueError, match="length_m"):
        route_head(square, 0.0)


# ------------------------------------------------------------------------------ errors


def test_address_without_the_ray_backend_is_a_usage_error(
    capsys: pytest.CaptureFixture[str],
) -> None:
    parse = build_parser().parse_args
    assert options_from_args(parse(["eval"])).backend == "pool"
    argv = ["eval", "--backend", "ray", "--address", "head:6379", "--out", "x"]
    ray = options_from_args(parse(argv))
    assert (ray.backend, ray.address) == ("ray", "head:6379")
    assert main(["eval", "--address", "127.0.0.1:6379"]) == 2
    assert "--address needs --backend ray" in capsys.readouterr().err
    assert main(["eval", "--backend", "ray", "--address", "no-port"]) == 2
    assert "HOST:PORT" in capsys.readouterr().err
    assert main(["eval", "--backend", "ray", "--address", "127.0.0.1:6379"]) == 2
    assert "--address needs --out DIR" in capsys.readouterr().err  # a folder every node sees
    assert address_endpoint("ray://[::1]:10001") == ("::1", 10001)
    assert address_endpoint("auto") is None


def test_missing_ray_names_the_extra(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(RayNotInstalled, match=r"\.\[cluster\]"):
        import_ray()
    assert main(["eval", "--backend", "ray", "--quick", "--out", str(tmp_path)]) == 1
    assert "`cluster` extra" in capsys.readouterr().err
    assert not (tmp_path / "summary.json").exists()


def test_an_address_where_nothing_listens_fails_at_once(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # free once closed
    argv = ["eval", "--backend", "ray", "--address", f"127.0.0.1:{port}", "--out", str(tmp_path)]
    assert main(argv) == 1
    assert f"cannot connect to the Ray cluster at 127.0.0.1:{port}" in capsys.readouterr().err
    with pytest.raises(RayConnectError), ray_jobs(address=f"127.0.0.1:{port}", num_cpus=1):
        pass


def test_ray_is_imported_only_for_the_ray_backend() -> None:
    code = (
        "import sys\n"
        "import server.cli, server.commands.eval, server.eval.pipeline, server.eval.ray_backend\n"
        "from server.cli import build_parser\n"
        "from server.commands.eval import options_from_args\n"
        "options_from_args(build_parser().parse_args(['eval', '--backend', 'ray']))\n"
        "assert 'ray' not in sys.modules, 'ray imported'\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_a_cluster_gets_this_processs_blas_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    """Workers of a cluster come from other shells: `ray.init` passes OPENBLAS_NUM_THREADS
    (which `retrace` sets) in the runtime environment; unset, none is passed."""
    from server.eval import ray_backend

    calls: list[dict[str, Any]] = []

    class FakeRay:
        def init(self, **kwargs: Any) -> None:
            calls.append(kwargs)

        def shutdown(self) -> None:
            pass

    monkeypatch.setattr(ray_backend, "import_ray", lambda: FakeRay())
    monkeypatch.setattr(ray_backend, "check_reachable", lambda address: None)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    with ray_jobs(address="head:6379", num_cpus=2):
        pass
    monkeypatch.delenv("OPENBLAS_NUM_THREADS")
    with ray_jobs(address="head:6379", num_cpus=2):
        pass
    assert calls == [
        {"address": "head:6379", "runtime_env": {"env_vars": {"OPENBLAS_NUM_THREADS": "1"}}},
        {"address": "head:6379", "runtime_env": None},
    ]
