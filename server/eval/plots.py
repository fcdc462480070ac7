"""PNG plots of `retrace eval` (matplotlib, Agg backend; arrays in, files out)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

METHOD_STYLE = {
    "zk": {"color": "tab:blue", "label": "Zhang-Kleeman"},
    "matsumoto": {"color": "black", "label": "Matsumoto baseline"},
}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return path


@dataclass(frozen=True, slots=True)
class RunLine:
    """One repeat for plotting: method + arrays."""

    method: str
    label: str
    xy: NDArray[np.float64]
    s_m: NDArray[np.float64]
    lateral_m: NDArray[np.float64]
    waypoints_s_m: NDArray[np.float64]
    waypoints_lateral_m: NDArray[np.float64]


def trajectories(
    path: Path,
    taught_xy: ArrayLike,
    runs: Sequence[RunLine],
    *,
    title: str,
    waypoints_xy: ArrayLike | None = None,
    zoom: tuple[float, float, float] | None = None,
) -> Path:
    """Repeated trajectories over the taught path (world metres).

    `zoom` = (x, y, half-size m) adds a second panel magnified around that point.
    """
    plt = _pyplot()
    taught = np.asarray(taught_xy, dtype=float)
    panels = 2 if zoom else 1
    fig, axes = plt.subplots(1, panels, figsize=(7 * panels, 6), squeeze=False)
    for ax in axes[0]:
        ax.plot(taught[:, 0], taught[:, 1], color="tab:red", lw=2.5, alpha=0.5, label="taught")
        seen: set[str] = set()
        for run in runs:
            style = METHOD_STYLE.get(run.method, {"color": "gray", "label": run.method})
            label = "_nolegend_" if run.method in seen else style["label"]
            seen.add(run.method)
            ax.plot(run.xy[:, 0], run.xy[:, 1], color=style["color"], lw=0.9, label=label)
        if waypoints_xy is not None:
            wp = np.asarray(waypoints_xy, dtype=float)
            if wp.size:
                ax.plot(wp[:, 0], wp[:, 1], "k+", ms=6, label="waypoints")
        ax.plot(*taught[0], "go", ms=8)
        ax.plot(*taught[-1], "rs", ms=8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
    if zoom:
        x, y, half = zoom
        axes[0][1].set_xlim(x - half, x + half)
        axes[0][1].set_ylim(y - half, y + half)
        axes[0][1].set_title("zoom")
    axes[0][0].set_title(title)
    axes[0][0].legend(fontsize=7, loc="best")
    return _save(fig, path)


def error_along_route(path: Path, runs: Sequence[RunLine], *, title: str) -> Path:
    """Signed lateral error (cm) against distance along the taught path, waypoints marked."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 4))
    for run in runs:
        style = METHOD_STYLE.get(run.method, {"color": "gray", "label": run.method})
        name = f"{style['label']} {run.label}".strip()
        ax.plot(run.s_m, 100 * run.lateral_m, color=style["color"], lw=0.8, label=name)
        ok = np.isfinite(run.waypoints_lateral_m)
        ax.plot(
            run.waypoints_s_m[ok],
            100 * run.waypoints_lateral_m[ok],
            "o",
            color=style["color"],
            ms=3,
        )
    for level in (-10, 10):
        ax.axhline(level, color="tab:red", lw=0.6, ls="--")
    ax.axhline(0, color="gray", lw=0.5)
    ax.set_xlabel("distance along taught path (m)")
    ax.set_ylabel("lateral offset (cm, + left)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


@dataclass(frozen=True, slots=True)
class IccExample:
    """One row of a Fig. 15/16-style figure."""

    label: str
    reference: NDArray[Any]
    measurement: NDArray[Any]
    shift_deg: NDArray[np.float64]
    icc: NDArray[np.float64]
    true_shift_deg: float = 0.0


def icc_examples(path: Path, rows: Sequence[IccExample], *, title: str) -> Path:
    """Patch-normalised reference/measurement images and their ICC curves."""
    plt = _pyplot()
    n = max(1, len(rows))
    fig, axes = plt.subplots(
        n, 3, figsize=(13, 1.9 * n), squeeze=False, gridspec_kw={"width_ratios": [2.2, 2.2, 1.6]}
    )
    for i, row in enumerate(rows):
        ax_ref, ax_cur, ax_icc = axes[i]
        ax_ref.imshow(row.reference, cmap="gray", aspect="auto")
        ax_cur.imshow(row.measurement, cmap="gray", aspect="auto")
        for ax in (ax_ref, ax_cur):
            ax.set_xticks([])
            ax.set_yticks([])
        ax_ref.set_ylabel(row.label, rotation=0, ha="right", va="center", fontsize=8)
        ax_icc.plot(row.shift_deg, row.icc, lw=0.9)
        ax_icc.axvline(row.true_shift_deg, color="tab:red", lw=0.6, ls="--")
        peak = int(np.argmax(row.icc))
        ax_icc.plot(row.shift_deg[peak], row.icc[peak], "r.", ms=6)
        ax_icc.tick_params(labelsize=7)
        ax_icc.grid(alpha=0.3)
    axes[0][0].set_title("reference (taught 12:37 sunny)", fontsize=9)
    axes[0][1].set_title("measurement", fontsize=9)
    axes[0][2].set_title("ICC vs shift (deg)", fontsize=9)
    fig.suptitle(title)
    return _save(fig, path)


def fig6(path: Path, distance: ArrayLike, error_deg: ArrayLike, *, separation_m: float) -> Path:
    """Maximum approximation error at the virtual reference vs distance to feature."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(np.asarray(distance) / separation_m, error_deg, lw=1.2)
    ax.axhline(0.5, color="tab:red", lw=0.6, ls="--", label="0.5 deg")
    ax.axvline(4.0, color="gray", lw=0.6, ls=":", label="4 x separation")
    ax.set_xlabel("distance to feature / reference separation")
    ax.set_ylabel("max approximation error (deg)")
    ax.set_title("Fig. 6: error of the linear interpolation")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, path)


def convergence_trajectories(
    path: Path,
    features_xy: ArrayLike,
    references_xy: ArrayLike,
    runs: Sequence[tuple[str, ArrayLike]],
    *,
    title: str,
) -> Path:
    """Figs. 7-8: feature layout (a) and robot trajectories of both methods (b)."""
    plt = _pyplot()
    feats = np.asarray(features_xy, dtype=float)
    refs = np.asarray(references_xy, dtype=float)
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(12, 4.5))
    ax_a.plot(feats[:, 0], feats[:, 1], "r.", ms=3, label="features")
    ax_a.plot(refs[:, 0], refs[:, 1], "kx", ms=5, label="reference poses")
    ax_a.set_aspect("equal", adjustable="datalim")
    ax_a.set_title("(a) features and reference poses")
    ax_a.legend(fontsize=7)
    ax_b.plot(refs[:, 0], refs[:, 1], "kx", ms=4, alpha=0.4)
    for method, xy in runs:
        arr = np.asarray(xy, dtype=float)
        style = METHOD_STYLE.get(method, {"color": "gray", "label": method})
        marker = "x" if method == "matsumoto" else None
        ax_b.plot(
            arr[:, 0],
            arr[:, 1],
            color=style["color"],
            marker=marker,
            ms=3,
            lw=1.0,
            label=style["label"],
        )
    ax_b.set_title("(b) trajectories")
    ax_b.set_xlabel("x (m)")
    ax_b.set_ylabel("y (m)")
    ax_b.grid(alpha=0.3)
    ax_b.legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


@dataclass(frozen=True, slots=True)
class SweepLine:
    """One method along a sweep axis (arrays over the axis values)."""

    method: str
    values: NDArray[np.float64]
    lateral_avg_cm: NDArray[np.float64]
    lateral_max_cm: NDArray[np.float64]
    completed: NDArray[np.bool_]
    progress: NDArray[np.float64]
    breaking_point: float | None


def sweep(
    path: Path, lines: Sequence[SweepLine], *, title: str, xlabel: str, limit_cm: float
) -> Path:
    """Lateral avg (dashed) and max (solid) over all samples (cm, log scale) and completion
    against a sweep axis; crosses mark failed runs, dotted verticals the breaking points."""
    plt = _pyplot()
    fig, (ax_err, ax_done) = plt.subplots(
        2, 1, figsize=(7, 6), sharex=True, gridspec_kw={"height_ratios": [2.2, 1]}
    )
    for line in lines:
        style = METHOD_STYLE.get(line.method, {"color": "gray", "label": line.method})
        color = style["color"]
        ax_err.plot(line.values, line.lateral_max_cm, "-o", color=color, ms=4,
                    label=f"{style['label']} max")  # fmt: skip
        ax_err.plot(line.values, line.lateral_avg_cm, "--", color=color, lw=1.0,
                    label=f"{style['label']} avg")  # fmt: skip
        failed = ~line.completed
        top = np.where(np.isfinite(line.lateral_max_cm), line.lateral_max_cm, limit_cm)
        ax_err.plot(line.values[failed], top[failed], "x", color="tab:red", ms=9, mew=2)
        ax_done.plot(line.values, 100 * line.progress, "-o", color=color, ms=4,
                     label=style["label"])  # fmt: skip
        if line.breaking_point is not None:
            for ax in (ax_err, ax_done):
                ax.axvline(line.breaking_point, color=color, ls=":", lw=1.2)
    ax_err.axhline(limit_cm, color="tab:red", lw=0.8, ls="--", label=f"{limit_cm:g} cm")
    ax_err.set_yscale("log")
    ax_err.set_ylabel("|lateral| over all samples (cm)")
    ax_err.set_title(title)
    ax_err.grid(alpha=0.3, which="both")
    ax_err.legend(fontsize=7)
    ax_done.set_ylim(-5, 105)
    ax_done.set_ylabel("route completed (%)")
    ax_done.set_xlabel(xlabel)
    ax_done.grid(alpha=0.3)
    return _save(fig, path)
