"""Results of `retrace eval` and the `summary.json` schema (DESIGN section 4).

``{"experiments": [{"name", "method", "condition", "completed", "lateral_cm": {"max", "avg",
"std"}, "along_cm": {...}}, ...], "seed": N}`` plus extra fields (group, route, progress,
stop reason, waypoint counts, timings) and, when computed, the convergence analysis.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server.eval.experiments import Experiment
from server.eval.metrics import pooled
from server.services.ground_truth import Stats, WaypointErrors, stats
from server.services.sample_errors import SampleErrors

#: A run counts as completed when the service says so AND the robot truly ended this close
#: to the end of the taught path (the navigator could believe it arrived elsewhere).
END_TOLERANCE_M = 1.0


@dataclass(frozen=True, slots=True)
class Trace:
    """Time series recorded during one run, for plots and metrics.

    Attributes
    ----------
    t_s : (M,) float
        Simulation time (s).
    truth_xy : (M, 2) float
        True robot position (m).
    profile_s_m, lateral_m : (M,) float
        Projection of the truth on the taught path (`metrics.project`).
    estimate_s_m : (M,) float
        Navigator's along-route estimate, in taught-path arclength (NaN if unknown).
    """

    t_s: NDArray[np.float64]
    truth_xy: NDArray[np.float64]
    profile_s_m: NDArray[np.float64]
    lateral_m: NDArray[np.float64]
    estimate_s_m: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LegResult:
    """One leg of a mission as it was driven and measured (`server.eval.missions_eval`).

    Attributes
    ----------
    route, direction : str
        The world's route name and "forward" or "reverse".
    from_m, to_m : float
        Where the leg starts and ends, on its route's axis as taught (m).
    run_id : int or None
        Its run (None: never started).
    state, stop_reason : str, str or None
        The run's end.
    samples : SampleErrors or None
        Lateral error over every step of the leg against its part of the taught path.
    waypoints : WaypointErrors
        At the waypoints of that part.
    end_error_m : float
        The leg's last true position to the taught path at `to_m` (m).
    turn_deg : float
        The turn on the spot its run made before it set off (deg; NaN unknown).
    """

    route: str
    direction: str
    from_m: float
    to_m: float
    run_id: int | None
    state: str
    stop_reason: str | None
    samples: SampleErrors | None
    waypoints: WaypointErrors
    end_error_m: float = math.nan
    turn_deg: float = math.nan

    def to_json(self) -> dict[str, Any]:
        return {
            "route": self.route,
            "direction": self.direction,
            "from_m": _finite(self.from_m, 2),
            "to_m": _finite(self.to_m, 2),
            "run_id": self.run_id,
            "state": self.state,
            "stop_reason": self.stop_reason,
            **_sample_json(self.samples),
            "lateral_cm": self.waypoints.lateral_stats_cm().to_json(),
            "along_cm": self.waypoints.along_stats_cm().to_json(),
            "waypoints": int(self.waypoints.s_m.size),
            "waypoints_reached": int(self.waypoints.reached.sum()),
            "end_error_m": _finite(self.end_error_m, 3),
            "turn_deg": _finite(self.turn_deg, 1),
        }


@dataclass(frozen=True, slots=True)
class MissionResult:
    """What a mission experiment adds to its `ExperimentResult`.

    Attributes
    ----------
    plan_as_expected : bool
        The planner chose the legs `Mission.expected` names.
    legs : tuple of LegResult
        The plan's legs in order (those never started too).
    goal_error_m : float
        The robot's true position once at rest to the taught path's true point at the goal
        (m).
    service_goal_error_m : float
        The mission service's own `metrics.goal_error_m` (taken as the last leg ended,
        before the robot has come to rest).
    handovers : int
        Junction hand-overs made (legs started after the first).
    """

    plan_as_expected: bool
    legs: tuple[LegResult, ...]
    goal_error_m: float
    service_goal_error_m: float
    handovers: int

    def to_json(self) -> dict[str, Any]:
        return {
            "plan": [
                {
                    "route": g.route,
                    "direction": g.direction,
                    "from_m": _finite(g.from_m, 2),
                    "to_m": _finite(g.to_m, 2),
                }
                for g in self.legs
            ],
            "plan_as_expected": self.plan_as_expected,
            "goal_error_m": _finite(self.goal_error_m, 3),
            "service_goal_error_m": _finite(self.service_goal_error_m, 3),
            "handovers": self.handovers,
            "legs": [g.to_json() for g in self.legs],
        }


@dataclass(frozen=True, slots=True)
class ExperimentResult:
    """The outcome of one closed-loop run.

    Attributes
    ----------
    experiment : Experiment
    completed : bool
        Run state "completed" and true end within `END_TOLERANCE_M` of the taught end.
    state : str
        Final run state from the services layer ("completed", "stopped", "error", ...).
    progress : float
        Final progress (0..1) along the route, from the true position when available.
    stop_reason : str | None
    waypoints : WaypointErrors
    end_error_m : float
        Distance of the final true position from the taught path's end.
    wall_s, sim_s : float
        Wall-clock and simulated duration of the run.
    service_metrics : dict
        `RunInfo.metrics` as reported by the services layer.
    samples : SampleErrors | None
        Lateral error over every step and at the turn exits (None when not measured).
    trace : Trace | None
        Kept in memory for plots; not written to the summary.
    error : str | None
        An exception message when the run could not be carried out at all.
    attempts : int
        Runs made (a run that lost the robot link is repeated; see `closed_loop`).
    measured : dict
        What the simulator measured of the run's disturbance (e.g. ``occlusion``: the
        fraction of the panorama its people cover).
    mission : MissionResult, optional
        A mission's plan, legs and goal error; `samples` and `waypoints` are then over all
        its legs (every step, hand-overs and turn-arounds included).
    """

    experiment: Experiment
    completed: bool
    state: str
    progress: float
    stop_reason: str | None
    waypoints: WaypointErrors
    end_error_m: float = math.nan
    wall_s: float = math.nan
    sim_s: float = math.nan
    service_metrics: Mapping[str, Any] = field(default_factory=dict)
    samples: SampleErrors | None = None
    trace: Trace | None = None
    error: str | None = None
    attempts: int = 1
    measured: Mapping[str, float] = field(default_factory=dict)
    mission: MissionResult | None = None

    @property
    def lateral_cm(self) -> Stats:
        return self.waypoints.lateral_stats_cm()

    @property
    def along_cm(self) -> Stats:
        return self.waypoints.along_stats_cm()

    def to_json(self) -> dict[str, Any]:
        """One entry of ``summary["experiments"]``."""
        e = self.experiment
        return {
            "name": e.name,
            "method": e.method,
            "condition": e.condition.name,
            "completed": bool(self.completed),
            "lateral_cm": self.lateral_cm.to_json(),
            "along_cm": self.along_cm.to_json(),
            **_sample_json(self.samples),
            "group": e.group,
            "experiences": e.experiences,
            "route": e.route,
            "label": e.label,
            "occluders": e.occluders,
            "odometry_corruption": e.corruption.label(),
            "disturbance": e.disturbance.label(),
            "measured": _jsonable(self.measured),
            "state": self.state,
            "progress": _finite(self.progress, 3),
            "stop_reason": self.stop_reason,
            "waypoints": int(self.waypoints.s_m.size),
            "waypoints_reached": int(self.waypoints.reached.sum()),
            "end_error_m": _finite(self.end_error_m, 3),
            "wall_s": _finite(self.wall_s, 1),
            "sim_s": _finite(self.sim_s, 1),
            "service_metrics": _jsonable(self.service_metrics),
            "error": self.error,
            "attempts": self.attempts,
            **(self.mission.to_json() if self.mission is not None else {}),
        }


def _sample_json(samples: SampleErrors | None) -> dict[str, Any]:
    if samples is not None:
        return samples.to_json()
    return {
        "lateral_all_cm": {"max": None, "avg": None, "p95": None, "steps": 0},
        "turn_exit_cm": {"max": None, "turns": None},
    }


def failed_result(experiment: Experiment, error: str) -> ExperimentResult:
    """A result for a run that raised before it could finish."""
    empty = np.empty(0)
    return ExperimentResult(
        experiment, False, "error", 0.0, error, WaypointErrors(empty, empty, empty), error=error
    )


def _finite(value: float, digits: int) -> float | None:
    return round(float(value), digits) if math.isfinite(value) else None


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return _finite(float(value), 4)
    if isinstance(value, (np.integer, int, bool, str)) or value is None:
        return value.item() if isinstance(value, np.generic) else value
    return str(value)


@dataclass(frozen=True, slots=True)
class GroupSummary:
    """Pooled statistics of one experiment group for one method."""

    group: str
    method: str
    runs: int
    completed: int
    lateral_cm: Stats
    along_cm: Stats
    worst_run_lateral_avg_cm: float


def summarise_groups(results: Sequence[ExperimentResult]) -> list[GroupSummary]:
    """Per (group, method): completion count and errors pooled over all waypoints."""
    keys: dict[tuple[str, str], list[ExperimentResult]] = {}
    for result in results:
        keys.setdefault((result.experiment.group, result.experiment.method), []).append(result)
    out = []
    for (group, method), items in keys.items():
        per_run_avg = [r.lateral_cm.avg for r in items if r.lateral_cm.n]
        out.append(
            GroupSummary(
                group,
                method,
                len(items),
                sum(r.completed for r in items),
                pooled(r.waypoints.lateral_m * 100 for r in items),
                pooled(r.waypoints.along_m * 100 for r in items),
                max(per_run_avg) if per_run_avg else math.nan,
            )
        )
    return out


@dataclass(frozen=True, slots=True)
class TargetCheck:
    """DESIGN section 5 targets for one method over all runs: at the waypoints
    (`lateral_*`, the paper's layout) and over every step (`all_*`, what the targets apply
    to since issue #17). The averages are the worst run's."""

    method: str
    runs: int
    completed: int
    lateral_avg_cm: float
    lateral_max_cm: float
    avg_ok: bool
    max_ok: bool
    all_avg_cm: float = math.nan
    all_max_cm: float = math.nan
    all_avg_ok: bool = False
    all_max_ok: bool = False

    @property
    def all_completed(self) -> bool:
        return self.completed == self.runs


def check_targets(
    results: Iterable[ExperimentResult],
    method: str,
    *,
    avg_cm: float = 3.0,
    max_cm: float = 10.0,
) -> TargetCheck:
    """Lateral avg <= `avg_cm` in every run, max <= `max_cm` over all runs, all completed.

    "Over all lighting conditions" is read strictly: the worst run's average must meet the
    average target, not just the pooled mean.
    """
    items = [r for r in results if r.experiment.method == method]
    per_run = [r.lateral_cm for r in items if r.lateral_cm.n]
    worst_avg = max((s.avg for s in per_run), default=math.nan)
    worst_max = max((s.max for s in per_run), default=math.nan)
    every = [r.samples for r in items if r.samples is not None and r.samples.steps]
    all_avg = max((s.avg_cm for s in every), default=math.nan)
    all_max = max((s.max_cm for s in every), default=math.nan)
    return TargetCheck(
        method,
        len(items),
        sum(r.completed for r in items),
        worst_avg,
        worst_max,
        math.isfinite(worst_avg) and worst_avg <= avg_cm,
        math.isfinite(worst_max) and worst_max <= max_cm,
        all_avg,
        all_max,
        math.isfinite(all_avg) and all_avg <= avg_cm,
        math.isfinite(all_max) and all_max <= max_cm,
    )


def summary(
    results: Sequence[ExperimentResult],
    seed: int,
    *,
    quick: bool,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The `summary.json` document (and the `--json` output)."""
    doc: dict[str, Any] = {
        "experiments": [r.to_json() for r in results],
        "seed": int(seed),
        "quick": bool(quick),
        "groups": [
            {
                "group": g.group,
                "method": g.method,
                "runs": g.runs,
                "completed": g.completed,
                "lateral_cm": g.lateral_cm.to_json(),
                "along_cm": g.along_cm.to_json(),
            }
            for g in summarise_groups(results)
        ],
    }
    if extra:
        doc.update(_jsonable(dict(extra)))
    return doc


def dumps(doc: Mapping[str, Any]) -> str:
    """Strict JSON (no NaN), indented."""
    return json.dumps(doc, indent=2, allow_nan=False)


def stats_from_json(d: Mapping[str, float | None]) -> Stats:
    """Inverse of `Stats.to_json` (n unknown: 1 when values are present)."""
    values = [math.nan if d.get(k) is None else float(d[k]) for k in ("max", "avg", "std")]  # type: ignore[arg-type]
    return Stats(values[0], values[1], values[2], 0 if math.isnan(values[1]) else 1)


__all__ = [
    "END_TOLERANCE_M",
    "ExperimentResult",
    "GroupSummary",
    "LegResult",
    "MissionResult",
    "TargetCheck",
    "Trace",
    "check_targets",
    "dumps",
    "failed_result",
    "stats",
    "stats_from_json",
    "summarise_groups",
    "summary",
]
