"""What `retrace eval` is asked to do (`EvalOptions`) and the parts every evaluation entry
point builds from it: the workers' stack, the route databases' folder, the job runner. The
matrix (`server.eval.pipeline`) and the sweeps (`server.eval.sweep_run`) both use them."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from server.config import RealismName
from server.eval.parallel import JobRunner, default_workers, map_jobs

if TYPE_CHECKING:
    from server.eval.closed_loop import StackConfig

#: Simulated seconds per wall second. An upper bound: the services loop holds simulated time
#: while it processes a frame, so a loaded machine runs slower but never degrades the loop.
DEFAULT_TIME_SCALE = 10.0

Backend = Literal["pool", "ray"]
BACKENDS: tuple[Backend, ...] = ("pool", "ray")


@dataclass(frozen=True, slots=True)
class EvalOptions:
    """What `retrace eval` runs.

    Attributes
    ----------
    quick : bool
        The reduced CI set (`experiments.quick_matrix`).
    seed : int
        World seed: a different seed builds a different world for the same experiments.
    out_dir : Path
        Where report.md, summary.json and the PNGs go.
    keep_db : bool
        Keep the route databases in ``out_dir/routes_db`` (else a temporary folder).
    keep_recordings : bool
        Keep every run's recorded steps in those databases (else only the run records).
    workers : int
        Worker processes for the closed-loop runs (one simulator stack each); with the
        ``ray`` backend the CPUs of its local instance.
    backend : {"pool", "ray"}
        Where the closed-loop jobs run: local "spawn" processes, or Ray tasks
        (`server.eval.ray_backend`).
    address : str, optional
        The Ray cluster to join (``HOST:PORT``); None starts a local Ray instance.
    time_scale : float
        Simulated seconds per wall second.
    groups : tuple of str, optional
        Only these experiment groups (default: all of the matrix).
    only : tuple of str, optional
        Only these experiment names (e.g. ``"ground_truth/8"``), both methods.
    methods : tuple of str, optional
        Only these methods (``"zk"``, ``"matsumoto"``; default both), e.g. to re-run only
        Zhang-Kleeman after a change that the baseline does not read.
    convergence, closed_loop, icc : bool
        Which sections to run.
    progress : bool
        Progress bar on stderr.
    world : str
        Simulator world name.
    realism : str
        Simulator preset (`server.sim.realism`): ``"easy"`` or ``"campus"``.
    """

    quick: bool = False
    seed: int = 0
    out_dir: Path = Path("eval-out")
    keep_db: bool = False
    keep_recordings: bool = False
    workers: int = field(default_factory=default_workers)
    backend: Backend = "pool"
    address: str | None = None
    time_scale: float = DEFAULT_TIME_SCALE
    groups: tuple[str, ...] | None = None
    only: tuple[str, ...] | None = None
    methods: tuple[str, ...] | None = None
    convergence: bool = True
    closed_loop: bool = True
    icc: bool = True
    progress: bool = True
    world: str = "campus"
    realism: RealismName = "campus"

    def __post_init__(self) -> None:
        from server.sim.realism import realism

        realism(self.realism)  # ValueError for an unknown preset
        if self.methods is not None:
            from server.eval.experiments import METHODS

            unknown = sorted(set(self.methods) - set(METHODS))
            if unknown or not self.methods:
                raise ValueError(
                    f"methods must be some of {', '.join(METHODS)}, got {list(self.methods)}"
                )
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.address is not None and self.backend != "ray":
            raise ValueError("--address needs --backend ray")
        if self.address is not None and not self.keep_db:
            raise ValueError(
                "--address needs --out DIR, a folder that every node of the cluster mounts at "
                "the same path (the workers copy the taught routes from it)"
            )


def stack_config(
    options: EvalOptions, db_root: Path, *, teach_length_m: float | None = None
) -> StackConfig:
    """The workers' `StackConfig` for `options`, databases under `db_root`."""
    from server.eval.closed_loop import StackConfig

    return StackConfig(
        world=options.world,
        seed=options.seed,
        time_scale=options.time_scale,
        db_root=db_root,
        keep_recordings=options.keep_recordings,
        teach_length_m=teach_length_m,
        realism=options.realism,
    )


@contextmanager
def route_db_root(options: EvalOptions) -> Iterator[Path]:
    """The folder for the route databases: ``out_dir/routes_db`` (kept, an absolute path so
    that every worker sees the same) with `options.keep_db`, else a temporary folder."""
    if options.keep_db:
        db_root = (options.out_dir / "routes_db").resolve()
        db_root.mkdir(parents=True, exist_ok=True)
        yield db_root
        return
    tmp = tempfile.mkdtemp(prefix="retrace-eval-")
    try:
        yield Path(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextmanager
def job_runner(options: EvalOptions, say: Callable[[str], None]) -> Iterator[tuple[JobRunner, int]]:
    """The closed-loop jobs' runner for `options.backend` and its worker count (Ray: the
    cluster's CPUs); a Ray session lasts as long as the context."""
    if options.backend == "pool":
        yield map_jobs, options.workers
        return
    from server.eval.ray_backend import ray_jobs

    with ray_jobs(address=options.address, num_cpus=options.workers) as jobs:
        say(f"eval: Ray, {jobs.nodes} node(s), {jobs.cpus} CPU(s)")
        yield jobs.map_jobs, jobs.cpus
