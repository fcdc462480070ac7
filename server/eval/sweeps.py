"""Robustness sweeps (issue #17): one disturbance at a time, both methods, the breaking points.

An `Axis` names what changes during the repeat and the values it takes, easiest first; its
`apply` maps one value onto the repeat's simulator condition (`experiments.Disturbance`,
`experiments.OdometryCorruption`), everything else at the defaults: the route taught at
12:37 sunny by the scripted operator, repeated under `SWEEP_CONDITION`. A method's
*breaking point* is the first value at which its run fails to complete or its lateral error
over all samples (`server.services.sample_errors`) exceeds `BREAK_LATERAL_CM`.

Pure: nothing here touches the simulator (`server.eval.sweep_run` runs the experiments).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.eval.experiments import (
    METHODS,
    NO_CORRUPTION,
    SIM_FEATURES,
    Condition,
    Disturbance,
    Experiment,
    OdometryCorruption,
    terrain_route,
)
from server.eval.results import ExperimentResult
from server.services.ground_truth import Stats, stats
from server.sim.robot_model import ModelLimits

#: A run breaks when it does not complete or its lateral max over all samples exceeds this.
BREAK_LATERAL_CM = 25.0
#: The repeat's lighting: sunny, 9 minutes after teaching (Table II's experiment 4).
SWEEP_CONDITION = Condition("12:46", "sunny")
#: The P3-AT's top speed in the simulator and the driver's subclass limits (m/s).
P3AT_TOP_SPEED_MPS = ModelLimits().top_speed_mps
#: `--quick`: the first this many metres of the short route (its corner at 30 m and 10 m of
#: exit); otherwise the whole medium route.
QUICK_LENGTH_M = 40.0

Apply = Callable[[float], tuple[Disturbance, OdometryCorruption]]


def _disturbed(field: str) -> Apply:
    """value -> a `Disturbance` with `field` set to it."""
    return lambda v: (Disturbance(**{field: float(v)}), NO_CORRUPTION)


def _wheel_radius(percent: float) -> tuple[Disturbance, OdometryCorruption]:
    return Disturbance(), OdometryCorruption(right_radius_error=percent / 100.0)


@dataclass(frozen=True, slots=True)
class Axis:
    """One sweep axis.

    Attributes
    ----------
    name, unit : as in the JSON (``"occlusion"``, ``"fraction"``).
    description : one line for the help and the report.
    values, quick_values : the points swept, easiest first (`--quick` takes the second).
    apply : value -> the repeat's (disturbance, odometry corruption).
    needs : the `SimHardware` keyword argument the axis drives, when the simulator has to
        provide it (None: the simulator already does everything).
    route_at : (route, value) -> the route each value is taught and repeated on, for an
        axis that holds while teaching as well (the terrain); None: one taught route.
    """

    name: str
    unit: str
    description: str
    values: tuple[float, ...]
    quick_values: tuple[float, ...]
    apply: Apply
    needs: str | None = None
    route_at: Callable[[str, float], str] | None = None

    def points(self, quick: bool) -> tuple[float, ...]:
        return self.quick_values if quick else self.values


AXES: dict[str, Axis] = {
    a.name: a
    for a in (
        Axis(
            "occlusion",
            "fraction",
            "fraction of the panorama covered by people standing beside the route",
            (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6),  # the most people beside it reach ~0.65
            (0.0, 0.2, 0.4, 0.6),
            _disturbed("occlusion"),
        ),
        Axis(
            "exposure",
            "stops",
            "auto-gain target offset between teaching and repeating (+ brighter)",
            (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0),
            (0.0, 1.0, 2.0, 4.0),
            _disturbed("exposure_stops"),
        ),
        Axis(
            "start_offset",
            "m",
            "lateral start offset to the left of the taught start",
            (0.0, 0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0),
            (0.0, 0.25, 0.5, 1.0),
            _disturbed("start_offset_m"),
        ),
        Axis(
            "odometry",
            "%",
            "wheel-radius imbalance: the right wheel's assumed radius too large by this",
            (0.0, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 16.0),
            (0.0, 2.0, 5.0, 10.0),
            _wheel_radius,
        ),
        Axis(
            "speed",
            "m/s",
            f"straight-section speed, 0.2 m/s to the P3-AT's top {P3AT_TOP_SPEED_MPS:g} m/s",
            (0.2, 0.4, 0.6, 0.8, 1.0, P3AT_TOP_SPEED_MPS),
            (0.2, 0.6, 0.9, P3AT_TOP_SPEED_MPS),
            _disturbed("speed_mps"),
        ),
        Axis(
            "structure",
            "fraction",
            "fraction of the scene's movable things moved, added or removed since teaching",
            (0.0, 0.1, 0.25, 0.5, 0.75, 1.0),
            (0.0, 0.25, 0.5, 1.0),
            _disturbed("structure"),
            needs=SIM_FEATURES["structure"],
        ),
        Axis(
            "season",
            "fraction",
            "how much later in the year than teaching: 1 = late autumn (20 % of the leaves, "
            "a dry lawn)",
            (0.0, 0.25, 0.5, 0.75, 1.0),
            (0.0, 0.5, 0.75, 1.0),
            _disturbed("season"),
            needs=SIM_FEATURES["season"],
        ),
        Axis(
            "terrain",
            "x campus",
            "amplitude of the ground's height field, taught and repeated on it (1 = the "
            "campus preset: 3 cm kerbs, 2.5 cm bumps, 1.2 cm rough grass, 0.25 m slopes)",
            (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0),
            (0.0, 1.0, 2.0, 4.0),
            lambda v: (Disturbance(), NO_CORRUPTION),
            route_at=terrain_route,
        ),
    )
}


def parse_axes(text: str) -> tuple[Axis, ...]:
    """``"occlusion,speed"`` -> their `Axis` objects, in that order.

    Raises
    ------
    ValueError
        For an empty list or an unknown name (the message lists the axes).
    """
    names = [part.strip() for part in text.split(",") if part.strip()]
    unknown = [n for n in names if n not in AXES]
    if unknown or not names:
        raise ValueError(
            f"unknown sweep axis {', '.join(map(repr, unknown)) or '(none given)'}; "
            f"axes: {', '.join(AXES)}"
        )
    return tuple(AXES[n] for n in dict.fromkeys(names))


def missing_feature(axis: Axis, sim_parameters: Iterable[str]) -> str | None:
    """Why the simulator cannot run `axis` (None when it can): the `SimHardware` keyword
    the axis needs is not among `sim_parameters`."""
    if axis.needs is None or axis.needs in set(sim_parameters):
        return None
    return (
        f"sweep axis {axis.name!r} needs a simulator feature this build does not have: "
        f"server.sim.hardware.SimHardware takes no {axis.needs!r} ({axis.description})"
    )


def experiment_name(axis: Axis, value: float) -> str:
    return f"sweep/{axis.name}/{value:g}"


def sweep_experiments(axes: Sequence[Axis], *, quick: bool) -> tuple[Experiment, ...]:
    """Every point of every axis, both methods, on the sweeps' route."""
    base_route = "short" if quick else "medium"
    out = []
    for axis in axes:
        for value in axis.points(quick):
            disturbance, corruption = axis.apply(value)
            route = base_route if axis.route_at is None else axis.route_at(base_route, value)
            for method in METHODS:
                out.append(
                    Experiment(
                        "sweep",
                        experiment_name(axis, value),
                        route,
                        SWEEP_CONDITION,
                        method,
                        corruption=corruption,
                        disturbance=disturbance,
                        waypoint_spacing_m=5.0 if quick else 10.0,
                        label=f"{axis.name} {value:g} {axis.unit}",
                    )
                )
    return tuple(out)


@dataclass(frozen=True, slots=True)
class SweepPoint:
    """One run of a sweep.

    Attributes
    ----------
    value : the axis value.
    method : ``"zk"`` or ``"matsumoto"``.
    completed : the run completed (`ExperimentResult.completed`).
    lateral_cm : |lateral| over all samples (cm; the first 5 m left out of a run that
        started off the path, as `lateral_all_cm`).
    extra : further JSON fields (waypoint errors, stop reason, measured disturbance, ...).
    """

    value: float
    method: str
    completed: bool
    lateral_cm: Stats
    extra: Mapping[str, Any]

    @property
    def broken(self) -> bool:
        """Not completed, or no lateral max, or a lateral max over `BREAK_LATERAL_CM`."""
        m = self.lateral_cm.max
        return not self.completed or not math.isfinite(m) or m > BREAK_LATERAL_CM

    def to_json(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "method": self.method,
            "completed": self.completed,
            "lateral_cm": self.lateral_cm.to_json(),
            **self.extra,
        }


def breaking_point(points: Iterable[SweepPoint], method: str) -> float | None:
    """The first value (in the order given) at which `method` breaks; None if it never does."""
    return next((p.value for p in points if p.method == method and p.broken), None)


def all_samples_cm(result: ExperimentResult) -> Stats:
    """|lateral| (cm) over every recorded step of a run, start skipped as `result.samples`
    says (NaN stats without a trace)."""
    trace, samples = result.trace, result.samples
    if trace is None or trace.lateral_m.size == 0:
        return stats(np.empty(0))
    counted = np.ones(trace.lateral_m.size, dtype=bool)
    if samples is not None and samples.skipped_start_m > 0:
        counted = trace.profile_s_m >= trace.profile_s_m[0] + samples.skipped_start_m
    return stats(np.abs(trace.lateral_m[counted]) * 100.0)


def point_from_result(value: float, result: ExperimentResult) -> SweepPoint:
    """The `SweepPoint` of one run."""
    doc = result.to_json()
    return SweepPoint(
        float(value),
        result.experiment.method,
        bool(result.completed),
        all_samples_cm(result),
        {
            "waypoint_lateral_cm": doc["lateral_cm"],
            "lateral_all_cm": doc["lateral_all_cm"],
            "state": result.state,
            "stop_reason": result.stop_reason,
            "progress": doc["progress"],
            "measured": doc["measured"],
            "wall_s": doc["wall_s"],
            "attempts": result.attempts,
        },
    )


@dataclass(frozen=True, slots=True)
class SweepResult:
    """One axis swept: its points (axis order, both methods) and the breaking points."""

    axis: Axis
    points: tuple[SweepPoint, ...]

    def breaking_points(self) -> dict[str, float | None]:
        return {method: breaking_point(self.points, method) for method in METHODS}

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.axis.name,
            "unit": self.axis.unit,
            "description": self.axis.description,
            "points": [p.to_json() for p in self.points],
            "breaking_point": self.breaking_points(),
        }


def collect(
    axes: Sequence[Axis], results: Iterable[ExperimentResult], *, quick: bool
) -> tuple[SweepResult, ...]:
    """Group run results (`sweep_experiments`' runs) into one `SweepResult` per axis."""
    by_key = {r.experiment.key: r for r in results}
    out = []
    for axis in axes:
        points = [
            point_from_result(value, by_key[f"{experiment_name(axis, value)}:{method}"])
            for value in axis.points(quick)
            for method in METHODS
        ]
        out.append(SweepResult(axis, tuple(points)))
    return tuple(out)


def sweep_doc(
    sweeps: Sequence[SweepResult], seed: int, extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """``{"sweeps": [{"name", "unit", "points": [...], "breaking_point": {...}}], "seed"}``."""
    return {"sweeps": [s.to_json() for s in sweeps], "seed": int(seed), **(extra or {})}


def breaking_table(sweeps: Sequence[SweepResult], wall_s: Mapping[str, float]) -> str:
    """Markdown: axis, values, each method's breaking point, wall time (s)."""

    def cell(v: float | None, unit: str) -> str:
        return "none" if v is None else f"{v:g} {unit}"

    rows = [
        "| axis | values | breaks: Zhang-Kleeman | breaks: Matsumoto | wall s |",
        "|---|---|---|---|---|",
    ]
    for s in sweeps:
        values = ", ".join(f"{p.value:g}" for p in s.points if p.method == METHODS[0])
        bp = s.breaking_points()
        rows.append(
            f"| {s.axis.name} | {values} {s.axis.unit} | {cell(bp['zk'], s.axis.unit)} | "
            f"{cell(bp['matsumoto'], s.axis.unit)} | {wall_s.get(s.axis.name, math.nan):.0f} |"
        )
    return "\n".join(rows)
