"""`retrace eval` end to end: convergence analysis, closed-loop experiments, report files."""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from server.config import RealismName
from server.eval.experiments import Experiment, matrix
from server.eval.parallel import JobRunner, default_workers, map_jobs
from server.eval.progress import Progress
from server.eval.report import Section, render
from server.eval.results import ExperimentResult, dumps, summary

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
    convergence: bool = True
    closed_loop: bool = True
    icc: bool = True
    progress: bool = True
    world: str = "campus"
    realism: RealismName = "easy"

    def __post_init__(self) -> None:
        from server.sim.realism import realism

        realism(self.realism)  # ValueError for an unknown preset
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.address is not None and self.backend != "ray":
            raise ValueError("--address needs --backend ray")
        if self.address is not None and not self.keep_db:
            raise ValueError(
                "--address needs --out DIR, a folder that every node of the cluster mounts at "
                "the same path (the workers copy the taught routes from it)"
            )


@dataclass(frozen=True, slots=True)
class EvalOutcome:
    """What one evaluation produced."""

    results: tuple[ExperimentResult, ...]
    summary: dict[str, Any]
    out_dir: Path
    report_path: Path
    summary_path: Path


def select_experiments(options: EvalOptions) -> tuple[Experiment, ...]:
    """The experiment matrix for `options`, filtered by group."""
    items = matrix(options.quick)
    if options.groups is not None:
        unknown = set(options.groups) - {e.group for e in items}
        if unknown:
            raise ValueError(f"no experiments in groups {sorted(unknown)} for this matrix")
        items = tuple(e for e in items if e.group in options.groups)
    if options.only is not None:
        unknown = set(options.only) - {e.name for e in items}
        if unknown:
            raise ValueError(f"no experiments named {sorted(unknown)} in this selection")
        items = tuple(e for e in items if e.name in options.only)
    return items


def run_eval(
    options: EvalOptions,
    *,
    log: Callable[[str], None] | None = None,
) -> EvalOutcome:
    """Run everything `options` asks for and write the output files."""
    out_dir = options.out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    say = log or (lambda text: print(text, file=sys.stderr, flush=True))
    if not options.progress:
        say = log or (lambda text: None)
    started = time.monotonic()
    sections: list[Section] = []
    notes: list[str] = []
    offline_future = None
    offline_pool = None
    if options.convergence or options.icc:
        say("eval: convergence analysis (Figs. 6-8) and ICC examples (Figs. 15-16)")
        if options.closed_loop and options.workers > 1:
            # overlap with teaching, which keeps only one worker busy
            from server.eval.parallel import worker_pool

            offline_pool = worker_pool(1)
            offline_future = offline_pool.submit(offline_sections, options)
        else:
            sections += offline_sections(options)
    results: tuple[ExperimentResult, ...] = ()
    workers = options.workers
    if options.closed_loop:
        from server.eval.closed_loop import run_experiments

        experiments = select_experiments(options)
        try:
            with route_db_root(options) as db_root:
                config = stack_config(options, db_root)
                bar = Progress(
                    len(experiments) + 1, title="eval", enabled=options.progress
                )  # +1: teaching
                with job_runner(options, say) as (runner, workers):
                    section, results = run_experiments(
                        experiments,
                        config,
                        workers=options.workers,
                        progress=bar,
                        out_dir=out_dir,
                        runner=runner,
                    )
                sections.append(section)
        except BaseException:
            if offline_pool is not None:
                offline_pool.shutdown(cancel_futures=True)
            raise
    if offline_future is not None and offline_pool is not None:
        try:
            sections = offline_future.result() + sections  # an analysis that failed raises
        finally:
            offline_pool.shutdown()
    elapsed = time.monotonic() - started
    extra: dict[str, Any] = {
        "wall_s": round(elapsed, 1),
        "workers": workers,
        "backend": options.backend,
        "time_scale": options.time_scale,
        "world": options.world,
        "realism": options.realism,
    }
    for section in sections:
        extra.update(section.data)
        notes.extend(section.notes)
    doc = summary(results, options.seed, quick=options.quick, extra=extra)
    md = render(
        results,
        seed=options.seed,
        quick=options.quick,
        figures=[f for s in sections for f in s.figures],
        sections=[(s.title, s.markdown) for s in sections if s.markdown],
        notes=notes,
        header_lines=[
            f"Wall time {elapsed:.0f} s on {workers} worker process(es)"
            f"{' (Ray)' if options.backend == 'ray' else ''}, "
            f"simulator time scale {options.time_scale:g}x."
        ],
    )
    report_path = out_dir / "report.md"
    report_path.write_text(md)
    summary_path = out_dir / "summary.json"
    summary_path.write_text(dumps(doc) + "\n")
    return EvalOutcome(tuple(results), doc, out_dir, report_path, summary_path)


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


def offline_sections(options: EvalOptions) -> list[Section]:
    """The analyses that need no closed loop: convergence (Figs. 6-8), ICC (Figs. 15-16).
    One that fails fails the evaluation (no report without it)."""
    sections: list[Section] = []
    if options.convergence:
        sections.append(_convergence(options.out_dir))
    if options.icc:
        sections.append(_icc(options.out_dir, options))
    return sections


def _convergence(out_dir: Path) -> Section:
    from server.eval.convergence import convergence_section

    return convergence_section(out_dir)


def _icc(out_dir: Path, options: EvalOptions) -> Section:
    from server.eval.icc_examples import icc_section

    section: Section = icc_section(
        out_dir, seed=options.seed, world=options.world, quick=options.quick
    )
    return section


def parse_groups(text: str | None) -> tuple[str, ...] | None:
    """``"lighting,long"`` -> ("lighting", "long")."""
    if not text:
        return None
    return tuple(part.strip() for part in text.split(",") if part.strip())


__all__: Sequence[str] = ["EvalOptions", "EvalOutcome", "Section", "run_eval", "select_experiments"]
