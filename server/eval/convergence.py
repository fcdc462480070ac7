"""Section (a) of `retrace eval`: the paper's convergence analysis (Figs. 6-8).

Fig. 6 and Figs. 7-8 come from `core.convergence` (pure functions); this module runs them for
both methods, turns the trajectories into numbers (final offset, the largest rate at which
the robot heads *away* from the route, heading smoothness, convergence distance) and plots.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from server.eval import plots
from server.eval.experiments import METHODS
from server.eval.report import Figure, Section, fmt, markdown_table

SEPARATION_M = 1.0
RADII = np.linspace(0.25, 10.0, 157) * SEPARATION_M
LAYOUTS = ("symmetric", "asymmetric")
HALF = 0.5


@dataclass(frozen=True, slots=True)
class TrajectoryStats:
    """Numbers of one Fig. 7/8 trajectory.

    Attributes
    ----------
    final_offset_m : |y| at the end.
    max_heading_away : largest sign(y) sin(heading) (> 0 means moving away from the route;
        the paper: with ZK "at no instant is the robot heading away from the reference route").
    heading_variation_rad : total |change of heading| (smoothness; lower is smoother).
    halved_at_m : distance travelled until |y| first falls to half the initial offset
        (NaN if never).
    """

    final_offset_m: float
    max_heading_away: float
    heading_variation_rad: float
    halved_at_m: float


def trajectory_stats(x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray) -> TrajectoryStats:
    """`TrajectoryStats` of sampled positions and headings."""
    away = np.sign(y_m) * np.sin(heading_rad)
    inside = np.nonzero(np.abs(y_m) <= HALF * abs(y_m[0]))[0]
    halved = float(x_m[inside[0]] - x_m[0]) if inside.size else float("nan")
    return TrajectoryStats(
        float(abs(y_m[-1])),
        float(away.max()),
        float(np.abs(np.diff(heading_rad)).sum()),
        halved,
    )


def convergence_section(out_dir: Path) -> Section:
    """Compute, plot, tabulate; returns a `report.Section`."""
    from core import convergence as cv

    errors = cv.approximation_error_curve(RADII, separation_m=SEPARATION_M)
    at4 = float(np.interp(4.0 * SEPARATION_M, RADII, errors))
    below = RADII[errors < 0.5]
    crossing = float(below[0]) if below.size else float("nan")
    plots.fig6(out_dir / "fig6-approximation-error.png", RADII, errors, separation_m=SEPARATION_M)
    figures = [Figure("Fig. 6: interpolation error", "fig6-approximation-error.png")]
    rows = []
    data: dict[str, Any] = {
        "fig6": {
            "error_deg_at_4x_separation": round(at4, 3),
            "radius_below_half_degree_x_separation": round(crossing / SEPARATION_M, 3),
        },
        "figs7_8": [],
    }
    for layout, fig in zip(LAYOUTS, ("7", "8"), strict=True):
        features = cv.symmetric_features() if layout == "symmetric" else cv.asymmetric_features()
        runs = []
        for method in METHODS:
            traj = cv.simulate_point_features(features, method)
            runs.append((method, np.stack([traj.x_m, traj.y_m], axis=1)))
            st = trajectory_stats(traj.x_m, traj.y_m, traj.heading_rad)
            rows.append(
                [
                    f"Fig. {fig} ({layout})",
                    method,
                    fmt(100 * st.final_offset_m, 2),
                    fmt(st.max_heading_away, 3),
                    fmt(st.heading_variation_rad, 3),
                    fmt(st.halved_at_m, 1),
                ]
            )
            data["figs7_8"].append(
                {
                    "layout": layout,
                    "method": method,
                    "final_offset_cm": round(100 * st.final_offset_m, 3),
                    "max_heading_away": round(st.max_heading_away, 4),
                    "heading_variation_rad": round(st.heading_variation_rad, 4),
                    "halved_at_m": None if np.isnan(st.halved_at_m) else round(st.halved_at_m, 2),
                }
            )
        refs = np.stack([np.arange(0.0, 20.0 + 1e-9, 1.0), np.zeros(21)], axis=1)
        name = f"fig{fig}-{layout}-features.png"
        plots.convergence_trajectories(
            out_dir / name,
            features,
            refs,
            runs,
            title=f"Fig. {fig}: {layout} feature distribution, 0.5 m initial offset",
        )
        figures.append(Figure(f"Fig. {fig}: {layout} features", name))
    table = markdown_table(
        [
            "layout",
            "method",
            "final \\|y\\| (cm)",
            "max heading-away rate",
            "total heading change (rad)",
            "offset halved after (m)",
        ],
        rows,
    )
    md = (
        f"Fig. 6: with features at 4x the reference separation the largest error of the "
        f"linear interpolation is {at4:.3f} deg (paper: below 0.5 deg); it falls below "
        f"0.5 deg from {crossing / SEPARATION_M:.2f}x the separation.\n\n"
        "Figs. 7-8: a straight route with references every 1 m, start 0.5 m to the left, "
        "along-route position from odometry, no dynamics (as in the paper). A positive "
        "heading-away rate means the robot moved away from the route at some instant.\n\n" + table
    )
    return Section("Convergence analysis (Figs. 6-8)", md, tuple(figures), {"convergence": data})
