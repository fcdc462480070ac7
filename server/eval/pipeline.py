"""`retrace eval` end to end: convergence analysis, closed-loop experiments, report files."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.eval.experiments import INDOOR_ROUTES, Experiment, matrix, world_route
from server.eval.options import (
    EvalOptions,
    job_runner,
    route_db_root,
    stack_config,
)
from server.eval.progress import Progress
from server.eval.report import Section, render
from server.eval.results import ExperimentResult, dumps, summary

if TYPE_CHECKING:
    pass


@dataclass(frozen=True, slots=True)
class EvalOutcome:
    """What one evaluation produced."""

    results: tuple[ExperimentResult, ...]
    summary: dict[str, Any]
    out_dir: Path
    report_path: Path
    summary_path: Path


def select_experiments(options: EvalOptions) -> tuple[Experiment, ...]:
    """The experiment matrix for `options`, filtered by group, name and method; runs on
    the routes into the lab (`INDOOR_ROUTES`) only under a realism preset that builds its
    interior.

    Raises
    ------
    ValueError
        For a group, name or method with no experiment, and for a group that runs only
        indoors (``indoor``) asked for under a preset without the interior (``easy``).
    """
    from server.sim.realism import realism

    items = matrix(options.quick)
    if not realism(options.realism).indoor:
        outdoors = tuple(e for e in items if world_route(e.route) not in INDOOR_ROUTES)
        indoor_only = {e.group for e in items} - {e.group for e in outdoors}
        indoor_names = {e.name for e in items} - {e.name for e in outdoors}
        asked = sorted(indoor_only & set(options.groups or ()))
        asked += sorted(indoor_names & set(options.only or ()))
        if asked:
            raise ValueError(f"{', '.join(asked)} need the lab's interior: use --realism campus")
        items = outdoors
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
    if options.methods is not None:
        items = tuple(e for e in items if e.method in options.methods)
        if not items:
            raise ValueError(f"no experiments of methods {list(options.methods)} in this selection")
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
