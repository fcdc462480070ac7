"""Progress bar text and the process-parallel job runner."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from server.eval.parallel import default_workers, map_jobs
from server.eval.progress import Progress


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_progress_lines_when_not_a_tty() -> None:
    out = io.StringIO()
    clock = FakeClock()
    bar = Progress(4, title="eval", stream=out, width=8, clock=clock)
    clock.t = 10.0
    bar.advance("a")
    clock.t = 20.0
    bar.advance("b")
    lines = out.getvalue().splitlines()
    assert lines == ["eval [##......] 1/4 10s eta 30s a", "eval [####....] 2/4 20s eta 20s b"]


def test_disabled_progress_prints_nothing() -> None:
    out = io.StringIO()
    bar = Progress(2, stream=out, enabled=False)
    bar.advance()
    bar.message("x")
    assert out.getvalue() == "" and bar.done == 1


def _square_with_pid(x: int) -> tuple[int, int]:
    if x < 0:
        raise RuntimeError(f"negative {x}")
    return x * x, os.getpid()


def test_map_jobs_inline_and_in_processes_agree() -> None:
    items = [1, 2, 3, 4]
    seen: list[int] = []
    inline = map_jobs(_square_with_pid, items, workers=1)
    parallel = map_jobs(_square_with_pid, items, workers=2, on_result=lambda i, _: seen.append(i))
    assert [v for v, _ in inline] == [v for v, _ in parallel] == [1, 4, 9, 16]
    assert {pid for _, pid in inline} == {os.getpid()}
    assert os.getpid() not in {pid for _, pid in parallel}
    assert sorted(seen) == [0, 1, 2, 3]


def test_map_jobs_errors_become_results_or_raise() -> None:
    out = map_jobs(_square_with_pid, [2, -1], workers=2, on_error=lambda i, e: (-1, str(e)))
    assert out[0][0] == 4 and out[1] == (-1, "negative -1")
    with pytest.raises(RuntimeError, match="negative"):
        map_jobs(_square_with_pid, [-3], workers=1)
    with pytest.raises(ValueError):
        map_jobs(_square_with_pid, [1], workers=0)
    assert default_workers() >= 1


def _record_pid_and_sleep(folder: str) -> None:
    Path(folder, str(os.getpid())).touch()
    time.sleep(120.0)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by its new parent) counts as gone
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().split(") ")[-1].startswith("Z"))


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
def test_workers_exit_when_the_parent_is_killed(tmp_path: Path) -> None:
    script = (
        "from server.eval.parallel import map_jobs\n"
        "from tests.server.eval.test_progress_parallel import _record_pid_and_sleep\n"
        f"map_jobs(_record_pid_and_sleep, [{str(tmp_path)!r}] * 2, workers=2)\n"
    )
    root = Path(__file__).resolve().parents[3]
    parent = subprocess.Popen([sys.executable, "-c", script], cwd=root)
    try:
        deadline = time.monotonic() + 60.0
        while len(list(tmp_path.iterdir())) < 2:
            assert time.monotonic() < deadline, "the workers did not start"
            assert parent.poll() is None, "the parent exited early"
            time.sleep(0.1)
        workers = [int(p.name) for p in tmp_path.iterdir()]
        assert all(_alive(pid) for pid in workers)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10.0)
        deadline = time.monotonic() + 10.0
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in workers), "workers outlived their parent"
    finally:
        if parent.poll() is None:
            parent.kill()
