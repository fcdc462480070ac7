"""`report.md`: the paper's tables, side by side for both methods (pure string formatting)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from server.eval.experiments import GROUPS, METHODS
from server.eval.results import ExperimentResult, check_targets, summarise_groups
from server.services.ground_truth import Stats

METHOD_TITLES = {"zk": "Zhang-Kleeman", "matsumoto": "Matsumoto baseline"}
GROUP_TITLES = {
    "quick": "Quick set (short route)",
    "lighting": "Lighting robustness (Table I, medium route)",
    "ground_truth": "Ground truth (Table II layout, medium route)",
    "occlusion": "Occlusion (pedestrians, market)",
    "long": "The long route",
    "indoor": "Indoors: the long route's last 47 m, through the lab's door (campus preset)",
    "odometry": "Odometry corruption during the repeat",
    "network": "Reverse runs and starts anywhere (medium route), missions (campus network)",
    "experiences": (
        "Experiences: the teaching alone, with two kept runs, and with one kept under the"
        " case (short route)"
    ),
    "selection": "Reference selection: fixed 35 cm / 5 deg against adaptive (ZK)",
    "sweep": "Robustness sweeps",
}


def fmt(value: float, digits: int = 1) -> str:
    """A number for a table cell; "–" for NaN."""
    return "–" if not math.isfinite(value) else f"{value:.{digits}f}"


def _stats_cells(s: Stats) -> list[str]:
    return [fmt(s.max), fmt(s.avg), fmt(s.std)]


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A GitHub-flavoured markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _outcome(result: ExperimentResult | None) -> str:
    if result is None:
        return "–"
    if result.completed:
        return "✔"
    why = result.stop_reason or result.state
    return f"✘ {100 * result.progress:.0f} % ({why})"


def _index(results: Iterable[ExperimentResult]) -> dict[tuple[str, str], ExperimentResult]:
    return {(r.experiment.name, r.experiment.method): r for r in results}


def _names(results: Iterable[ExperimentResult], group: str) -> list[str]:
    seen: dict[str, None] = {}
    for r in results:
        if r.experiment.group == group:
            seen.setdefault(r.experiment.name, None)
    return list(seen)


def table_ii(results: Sequence[ExperimentResult], method: str, group: str) -> str:
    """Table II layout for one method: Exp | Time | Weather | |x| max avg std | |y| ..."""
    index = _index(results)
    rows = []
    for name in _names(results, group):
        r = index.get((name, method))
        if r is None:
            continue
        c = r.experiment.condition
        rows.append(
            [
                r.experiment.label or name,
                c.time,
                c.weather,
                *_stats_cells(r.lateral_cm),
                *_stats_cells(r.along_cm),
                f"{int(r.waypoints.reached.sum())}/{r.waypoints.s_m.size}",
                _outcome(r),
            ]
        )
    header = [
        "Exp.",
        "Time",
        "Weather",
        "\\|x\\| max (cm)",
        "\\|x\\| avg",
        "\\|x\\| std",
        "\\|y\\| max (cm)",
        "\\|y\\| avg",
        "\\|y\\| std",
        "waypoints",
        "completed",
    ]
    return markdown_table(header, rows)


def side_by_side(results: Sequence[ExperimentResult], group: str) -> str:
    """One row per experiment: outcome and lateral/along stats for both methods."""
    index = _index(results)
    rows = []
    for name in _names(results, group):
        first = next(index[(name, m)] for m in METHODS if (name, m) in index)
        e = first.experiment
        row = [e.label or name, e.condition.time, e.condition.weather]
        if group == "occlusion":
            row.append(e.occluders)
        if group == "odometry":
            row.append(e.corruption.label())
        for method in METHODS:
            r = index.get((name, method))
            if r is None:
                row += ["–"] * 6
                continue
            lat = r.lateral_cm
            every = r.samples
            row += [
                _outcome(r),
                fmt(lat.avg),
                fmt(lat.max),
                fmt(every.max_cm) if every is not None else "–",
                fmt(every.turn_exit_max_cm) if every is not None else "–",
                fmt(r.along_cm.avg),
            ]
        rows.append(row)
    header = ["Exp.", "Time", "Weather"]
    if group == "occlusion":
        header.append("occluders")
    if group == "odometry":
        header.append("corruption")
    for method in METHODS:
        short = "ZK" if method == "zk" else "Mat."
        header += [
            f"{short} completed",
            f"{short} \\|x\\| avg",
            f"{short} \\|x\\| max",
            f"{short} \\|x\\| max, every step",
            f"{short} \\|x\\| max, turn exits",
            f"{short} \\|y\\| avg",
        ]
    return markdown_table(header, rows)


def missions_table(results: Sequence[ExperimentResult]) -> str:
    """One row per mission, condition and method: the plan it drove, completion, |x| over
    every step of every leg, at the waypoints, and the goal error."""
    rows = []
    for r in results:
        m = r.mission
        e = r.experiment
        if m is None or e.mission is None:
            continue
        every = r.samples
        lateral_all = (
            ["–"] * 3
            if every is None
            else [fmt(every.max_cm), fmt(every.avg_cm), fmt(every.p95_cm)]
        )
        plan = ", ".join(
            f"{g.route} {'fwd' if g.direction == 'forward' else 'rev'}" for g in m.legs
        )
        rows.append(
            [
                e.mission.slug, f"{e.condition.time} {e.condition.sky}",
                "ZK" if e.method == "zk" else "Mat.", plan + ("" if m.plan_as_expected else " (!)"),
                _outcome(r),
                *lateral_all,
                fmt(r.lateral_cm.avg), fmt(r.lateral_cm.max), fmt(r.along_cm.avg),
                fmt(100 * m.goal_error_m, 0),
            ]
        )  # fmt: skip
    header = [
        "mission", "condition", "method", "legs", "completed", "\\|x\\| every step max (cm)",
        "avg", "p95", "at waypoints avg", "max", "\\|y\\| avg", "goal error (cm)",
    ]  # fmt: skip
    return markdown_table(header, rows)


def success_line(results: Sequence[ExperimentResult], group: str) -> str:
    """ "Success rate: ZK a/n, Matsumoto b/n"."""
    parts = []
    for method in METHODS:
        items = [
            r for r in results if r.experiment.group == group and r.experiment.method == method
        ]
        if items:
            done = sum(r.completed for r in items)
            parts.append(f"{METHOD_TITLES[method]} {done}/{len(items)}")
    return "Success rate: " + ", ".join(parts) + "."


def groups_table(results: Sequence[ExperimentResult]) -> str:
    """Pooled per group and method (all waypoints of all runs)."""
    rows = []
    for g in summarise_groups(results):
        rows.append(
            [
                GROUP_TITLES.get(g.group, g.group),
                METHOD_TITLES.get(g.method, g.method),
                f"{g.completed}/{g.runs}",
                *_stats_cells(g.lateral_cm),
                fmt(g.worst_run_lateral_avg_cm),
                *_stats_cells(g.along_cm),
            ]
        )
    header = [
        "group",
        "method",
        "completed",
        "\\|x\\| max (cm)",
        "\\|x\\| avg",
        "\\|x\\| std",
        "worst run \\|x\\| avg",
        "\\|y\\| max (cm)",
        "\\|y\\| avg",
        "\\|y\\| std",
    ]
    return markdown_table(header, rows)


def targets_section(results: Sequence[ExperimentResult]) -> str:
    """DESIGN section 5 targets: met or missed, per method."""
    lines = [
        "Targets (DESIGN section 5): lateral error avg <= 3 cm in every run, max <= 10 cm, "
        "every run completed. They apply to the error over every step (a run that started "
        "off the path leaves out its first 5 m); the paper's waypoint figures are beside them.",
        "",
        "",
    ]
    rows = []
    for method in METHODS:
        t = check_targets(results, method)
        if not t.runs:
            continue
        rows.append(
            [
                METHOD_TITLES[method],
                f"{t.completed}/{t.runs}" + (" ✔" if t.all_completed else " ✘"),
                fmt(t.all_avg_cm) + (" ✔" if t.all_avg_ok else " ✘"),
                fmt(t.all_max_cm) + (" ✔" if t.all_max_ok else " ✘"),
                fmt(t.lateral_avg_cm),
                fmt(t.lateral_max_cm),
            ]
        )
    header = [
        "method",
        "completed",
        "worst run \\|x\\| avg, every step (cm)",
        "\\|x\\| max, every step (cm)",
        "at waypoints: worst run avg",
        "at waypoints: max",
    ]
    return "\n".join(lines) + markdown_table(header, rows)


@dataclass(frozen=True, slots=True)
class Figure:
    """A plot written next to the report."""

    title: str
    filename: str
    caption: str = ""


@dataclass(frozen=True, slots=True)
class Section:
    """A part of the report produced by an analysis step."""

    title: str = ""
    markdown: str = ""
    figures: tuple[Figure, ...] = ()
    data: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()


def render(
    results: Sequence[ExperimentResult],
    *,
    seed: int,
    quick: bool,
    figures: Sequence[Figure] = (),
    sections: Sequence[tuple[str, str]] = (),
    notes: Sequence[str] = (),
    header_lines: Sequence[str] = (),
) -> str:
    """The whole `report.md`."""
    out = [
        "# Retrace evaluation" + (" (quick set)" if quick else ""),
        "",
        f"World seed {seed}. Every route taught once at 12:37, sunny; each experiment run with "
        "both the Zhang-Kleeman method (ZK) and the Matsumoto single-nearest-reference "
        "baseline on the same world and conditions. |x| = lateral offset from the taught "
        "path, |y| = along-route localisation error, both at the paper's waypoints (every 10 m, "
        "none in turns) unless the column says every step or turn exits (the 10 m after each "
        "sharp turn) (cm).",
        "",
    ]
    out += [*header_lines, ""] if header_lines else []
    if results:
        out += ["## Targets", "", targets_section(results), "", "## Summary by group", ""]
        out += [groups_table(results), ""]
    for group in GROUPS:
        if not any(r.experiment.group == group for r in results):
            continue
        out += [f"## {GROUP_TITLES[group]}", "", success_line(results, group), ""]
        out += [side_by_side(results, group), ""]
        if any(r.mission is not None and r.experiment.group == group for r in results):
            out += ["### Missions", "", missions_table(results), ""]
        if group in ("ground_truth", "quick", "long", "indoor", "network"):
            for method in METHODS:
                out += [f"### {METHOD_TITLES[method]}: Table II layout", ""]
                out += [table_ii(results, method, group), ""]
    for title, body in sections:
        if body:
            out += [f"## {title}", "", body, ""]
    if figures:
        out += ["## Figures", ""]
        for fig in figures:
            out += [f"### {fig.title}", "", f"![{fig.title}]({fig.filename})", ""]
            if fig.caption:
                out += [fig.caption, ""]
    if notes:
        out += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(out)
