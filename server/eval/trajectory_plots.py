"""Figures of the closed-loop experiments: trajectories over the taught path and the lateral
error along the route (the worst Zhang-Kleeman run of each group beside its baseline)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from server.eval import plots
from server.eval.experiments import GROUPS, NETWORK
from server.eval.report import GROUP_TITLES, Figure
from server.eval.results import ExperimentResult
from server.services.ground_truth import point_at


def _line(r: ExperimentResult, label: str = "") -> plots.RunLine | None:
    if r.trace is None:
        return None
    return plots.RunLine(
        r.experiment.method,
        label,
        r.trace.truth_xy,
        r.trace.profile_s_m,
        r.trace.lateral_m,
        r.waypoints.s_m,
        r.waypoints.lateral_m,
    )


def worst(results: Sequence[ExperimentResult], method: str = "zk") -> ExperimentResult | None:
    """The run of `method` with the largest lateral max (failed runs first)."""
    items = [r for r in results if r.experiment.method == method]
    if not items:
        return None

    def badness(r: ExperimentResult) -> tuple[int, float]:
        m = r.lateral_cm.max
        return (0 if r.completed else 1, m if math.isfinite(m) else math.inf)

    return max(items, key=badness)


def closed_loop_figures(
    results: Sequence[ExperimentResult], taught: Mapping[str, Any], out_dir: Path
) -> list[Figure]:
    """Write the PNGs; returns their report entries."""
    figures: list[Figure] = []
    for group in GROUPS:
        items = [r for r in results if r.experiment.group == group]
        if not items:
            continue
        route = items[0].experiment.route
        t = taught.get(route)
        if t is None or route == NETWORK:  # a mission's legs lie on several routes
            continue
        items = [r for r in items if r.experiment.route == route]
        slug = group.replace("_", "-")
        lines = [ln for ln in (_line(r) for r in items) if ln is not None]
        bad = worst(items)
        zoom = None
        if bad is not None and bad.waypoints.reached.any():
            k = int(np.nanargmax(np.abs(bad.waypoints.lateral_m)))
            x, y = point_at(t.path_xy, bad.waypoints.s_m[k])
            zoom = (float(x), float(y), 1.5)
        spacing = items[0].experiment.waypoint_spacing_m
        wp_xy = point_at(t.path_xy, t.waypoints(spacing))
        name = f"trajectories-{slug}.png"
        plots.trajectories(
            out_dir / name,
            t.path_xy,
            lines,
            title=f"{GROUP_TITLES[group]}: all runs",
            waypoints_xy=wp_xy,
            zoom=zoom,
        )
        figures.append(
            Figure(
                f"Trajectories: {GROUP_TITLES[group]}",
                name,
                "True trajectories of every run (blue: Zhang-Kleeman, black: Matsumoto) over "
                "the taught path (red); the right panel zooms on the worst ZK waypoint.",
            )
        )
        if bad is None:
            continue
        partner = next(
            (r for r in items if r.experiment.name == bad.experiment.name and r is not bad), None
        )
        pair = [
            ln
            for ln in (
                _line(bad, bad.experiment.condition.name),
                _line(partner, partner.experiment.condition.name) if partner else None,
            )
            if ln is not None
        ]
        if not pair:
            continue
        name = f"error-{slug}.png"
        plots.error_along_route(
            out_dir / name,
            pair,
            title=f"Lateral error along the route: {bad.experiment.name} "
            f"({bad.experiment.condition.name})",
        )
        figures.append(
            Figure(
                f"Error along the route: {bad.experiment.name}",
                name,
                "Worst Zhang-Kleeman run of the group (largest waypoint |x|) and the baseline "
                "under the same condition; dots are the waypoints, dashed lines ±10 cm.",
            )
        )
    return figures
