"""`retrace eval --sweep`: run the robustness sweeps (`server.eval.sweeps`) and write
sweeps.json, sweeps.md and one PNG per axis.

The route is taught once (`closed_loop.teach_routes`); then each axis's runs, both methods at
every value, go to the same job runner as the experiment matrix (local processes or Ray),
so a seed gives the same points on every invocation.
"""

from __future__ import annotations

import inspect
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from server.eval.experiments import world_route
from server.eval.options import EvalOptions, job_runner, route_db_root, stack_config
from server.eval.progress import Progress
from server.eval.results import ExperimentResult, dumps
from server.eval.sweeps import (
    BREAK_LATERAL_CM,
    QUICK_LENGTH_M,
    Axis,
    SweepResult,
    breaking_table,
    collect,
    missing_feature,
    sweep_doc,
    sweep_experiments,
)


class SweepUnavailable(ValueError):
    """An axis needs a simulator feature this build does not have."""


def check_axes(axes: Sequence[Axis]) -> None:
    """Raise `SweepUnavailable` (naming what is missing) for axes the simulator cannot run."""
    from server.sim.hardware import SimHardware

    parameters = inspect.signature(SimHardware.__init__).parameters
    problems = [p for p in (missing_feature(a, parameters) for a in axes) if p is not None]
    if problems:
        raise SweepUnavailable("; ".join(problems))


@dataclass(frozen=True, slots=True)
class SweepOutcome:
    """What `run_sweeps` produced: the JSON document and where the files went."""

    sweeps: tuple[SweepResult, ...]
    doc: dict[str, Any]
    json_path: Path
    report_path: Path


def run_sweeps(
    axes: Sequence[Axis],
    options: EvalOptions,
    *,
    log: Callable[[str], None] | None = None,
    route_length_m: float | None = None,
) -> SweepOutcome:
    """Teach the sweeps' route once, run every axis, write the files (`options.out_dir`).

    `route_length_m` shortens the route (m; default: `QUICK_LENGTH_M` with `options.quick`,
    else the whole route)."""
    from server.eval.closed_loop import run_taught, teach_routes

    check_axes(axes)
    say = log or (lambda text: print(text, file=sys.stderr, flush=True))
    out_dir = options.out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    experiments = sweep_experiments(axes, quick=options.quick)
    wall: dict[str, float] = {}
    results: list[ExperimentResult] = []
    if route_length_m is None and options.quick:
        route_length_m = QUICK_LENGTH_M
    with route_db_root(options) as db_root:
        config = stack_config(options, db_root, teach_length_m=route_length_m)
        bar = Progress(len(experiments) + 1, title="sweeps", enabled=options.progress)
        with job_runner(options, say) as (runner, workers):
            routes = tuple(dict.fromkeys(e.route for e in experiments))
            taught, errors = teach_routes(
                routes, config, workers=workers, progress=bar, runner=runner
            )
            for axis in axes:
                t0 = time.monotonic()
                mine = [e for e in experiments if e.name.startswith(f"sweep/{axis.name}/")]
                results += run_taught(
                    mine, taught, errors, config, workers=workers, progress=bar, runner=runner
                )
                wall[axis.name] = time.monotonic() - t0
    sweeps = collect(axes, results, quick=options.quick)
    figures = [sweep_figure(s, out_dir) for s in sweeps]
    doc = sweep_doc(
        sweeps,
        options.seed,
        {
            "quick": options.quick,
            "route": world_route(experiments[0].route) if experiments else None,
            "route_length_m": _route_length(taught),
            "condition": experiments[0].condition.name if experiments else None,
            "break_lateral_cm": BREAK_LATERAL_CM,
            "axis_wall_s": {k: round(v, 1) for k, v in wall.items()},
            "wall_s": round(time.monotonic() - started, 1),
            "workers": workers,
            "backend": options.backend,
        },
    )
    json_path = out_dir / "sweeps.json"
    json_path.write_text(dumps(doc) + "\n")
    report_path = out_dir / "sweeps.md"
    report_path.write_text(_report(sweeps, wall, figures, doc))
    return SweepOutcome(sweeps, doc, json_path, report_path)


def _route_length(taught: dict[str, Any]) -> float | None:
    lengths = [round(float(t.length_m), 1) for t in taught.values()]
    return lengths[0] if lengths else None


def sweep_figure(sweep: SweepResult, out_dir: Path) -> str:
    """Write ``sweep-<axis>.png``; returns its file name."""
    from server.eval import plots

    bp = sweep.breaking_points()
    lines = []
    for method in bp:
        pts = [p for p in sweep.points if p.method == method]
        lines.append(
            plots.SweepLine(
                method,
                np.array([p.value for p in pts]),
                np.array([p.lateral_cm.avg for p in pts]),
                np.array([p.lateral_cm.max for p in pts]),
                np.array([p.completed for p in pts]),
                np.array([_progress(p.extra.get("progress")) for p in pts]),
                bp[method],
            )
        )
    name = f"sweep-{sweep.axis.name.replace('_', '-')}.png"
    plots.sweep(
        out_dir / name,
        lines,
        title=f"Sweep: {sweep.axis.name} ({sweep.axis.description})",
        xlabel=f"{sweep.axis.name} ({sweep.axis.unit})",
        limit_cm=BREAK_LATERAL_CM,
    )
    return name


def _progress(value: Any) -> float:
    return float(value) if isinstance(value, (int, float)) else 0.0


def _report(
    sweeps: Sequence[SweepResult], wall: dict[str, float], figures: Sequence[str], doc: Any
) -> str:
    lines = [
        "# Robustness sweeps",
        "",
        f"Seed {doc['seed']}, route {doc['route']} ({doc['route_length_m']} m), repeat under "
        f"{doc['condition']}; a run breaks when it does not complete or its |lateral| over "
        f"all samples exceeds {BREAK_LATERAL_CM:g} cm. Wall time {doc['wall_s']:.0f} s on "
        f"{doc['workers']} worker(s).",
        "",
        breaking_table(sweeps, wall),
        "",
    ]
    for name in figures:
        lines += [f"![{name}]({name})", ""]
    return "\n".join(lines)


__all__ = ["SweepOutcome", "SweepUnavailable", "check_axes", "run_sweeps", "sweep_figure"]
