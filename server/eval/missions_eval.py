"""Missions in `retrace eval`'s ``network`` group (issue 16): the campus network taught into
one database, each mission driven through the mission service on the simulator and
measured against the taught paths of its legs.

Teaching (`teach_network`): the routes `NETWORK_ROUTES` one after the other in one
runtime, 12:37 sunny, references selected after each (which queues the route's junction
scan, `server.services.junctions`); then the scans are waited for, and each junction found is
placed by the ground truth (the teaching frames' true position at its distance on either
route) and compared with where the world's routes truly meet (`true_junctions`).

A mission (`run_mission`): the robot is put on the start route, facing along it; the
mission service (`Runtime.missions`, as `POST /api/missions`) plans from where it finds the
robot and drives the legs as runs (`server.services.mission_runner`). The script steps the
simulator while a run is active or the robot still moves, and waits (wall clock) while the
runner hands over between legs, so every leg starts with the robot at rest on the same
simulated step on every invocation. Each leg's recorded steps are measured against its part
of its route's taught path (`TaughtPath.between`, read from the other end for a reverse
leg) with the run metrics' own code (`path_errors`). The mission's lateral error over every
step pools all legs' steps with none left out (the first steps after each hand-over and
each turn on the spot included); its waypoints are every leg's. The goal error is the true
position once at rest to the taught path's true point at the goal.
"""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from server.eval.closed_loop import (
    MAX_RUN_WALL_S,
    TEACH_ATTEMPTS,
    StackConfig,
    TaughtRoute,
    _sim,
    _worker_db,
    make_runtime,
    pose_on_path,
    sim_condition,
    teach_on,
)
from server.eval.experiments import NETWORK, NETWORK_ROUTES, TEACH_CONDITION, Experiment
from server.eval.report import fmt, markdown_table
from server.eval.results import (
    END_TOLERANCE_M,
    ExperimentResult,
    LegResult,
    MissionResult,
    failed_result,
)
from server.services.ground_truth import WaypointErrors, arclength, point_at
from server.services.metrics import TaughtPath, path_errors, reversed_path
from server.services.sample_errors import SampleErrors, lateral_figures
from server.store.db import RouteStore
from server.store.network import JunctionRecord

if TYPE_CHECKING:
    from core.junction_check import Checked
    from server.services.missions import MissionInfo
    from server.services.runtime import Runtime
    from server.sim.hardware import SimHardware
    from server.sim.stepping import Stepper

#: Wall seconds to wait for the junction scans after the last route is taught.
SCAN_WAIT_S = 1800.0
#: A junction found this close (m) to where the world's routes truly meet is right.
JUNCTION_TOLERANCE_M = 1.0
#: The evaluation plays the operator who looks at the map: junctions the ground truth
#: says are wrong (not `FoundJunction.right`) are removed (`JunctionService.remove`,
#: `DELETE /api/junctions/{id}`) before the missions, and the report lists them. Without it
#: a plan through one stops at its hand-over (the robot is not found on the next route).
REMOVE_WRONG_JUNCTIONS = True
#: Simulated seconds a mission may take per metre of its routes' length, plus this much.
MISSION_S_PER_M = 2.0 / 0.45
MISSION_EXTRA_S = 120.0
#: A leg's part of the taught path is continued straight this far (m) at both ends, so a
#: robot short of or past them (a hand-over's overshoot) is measured by its offset across
#: the path, not by its distance from the end point.
LEG_EXTENSION_M = 2.0
#: Wall seconds between the steps the script grants while the mission is planned or hands
#: over between legs (the driver counts a link lost after 2 s without a status packet).
HANDOVER_STEP_S = 0.1


@dataclass(frozen=True, slots=True)
class FoundJunction:
    """A junction the scans found, placed by the ground truth.

    Attributes
    ----------
    route_a, route_b : str
        World route names.
    distance_a_m, distance_b_m : float
        Where on each (m, the route's axis as taught).
    relative_heading_deg, confidence : float
        As the scan recorded them.
    truth_a, truth_b : (float, float)
        The teaching frames' true position at those distances (m).
    true_junction : (float, float) or None
        The nearest place where the world's routes meet (`true_junctions`).
    error_m : float
        Distance from the midpoint of `truth_a`, `truth_b` to `true_junction` (m).
    removed : bool
        Removed before the missions, as wrong (`REMOVE_WRONG_JUNCTIONS`).
    left_out_m : float or None
        Found by a scan but left out by the map check (`core.junction_check`): how far
        apart its ends lay on the map (m); None when it was kept.
    """

    route_a: str
    distance_a_m: float
    route_b: str
    distance_b_m: float
    relative_heading_deg: float
    confidence: float
    truth_a: tuple[float, float]
    truth_b: tuple[float, float]
    true_junction: tuple[float, float] | None
    error_m: float
    removed: bool = False
    left_out_m: float | None = None

    @property
    def gap_m(self) -> float:
        """How far apart its two ends truly are (m)."""
        return math.dist(self.truth_a, self.truth_b)

    @property
    def right(self) -> bool:
        return self.error_m <= JUNCTION_TOLERANCE_M and self.gap_m <= JUNCTION_TOLERANCE_M

    def to_json(self) -> dict[str, Any]:
        return {
            "route_a": self.route_a,
            "distance_a_m": round(self.distance_a_m, 2),
            "route_b": self.route_b,
            "distance_b_m": round(self.distance_b_m, 2),
            "relative_heading_deg": round(self.relative_heading_deg, 1),
            "confidence": round(self.confidence, 3),
            "truth_a": [round(v, 2) for v in self.truth_a],
            "truth_b": [round(v, 2) for v in self.truth_b],
            "gap_m": round(self.gap_m, 3),
            "true_junction": None if self.true_junction is None else list(self.true_junction),
            "error_m": round(self.error_m, 3) if math.isfinite(self.error_m) else None,
            "right": self.right,
            "removed": self.removed,
            "left_out_m": None if self.left_out_m is None else round(self.left_out_m, 2),
        }


@dataclass(frozen=True, slots=True)
class TaughtNetwork:
    """The network routes taught into one database (`db_dir`), with the junctions found.

    `route` is `NETWORK` (the `Experiment.route` of a mission); the other attributes are
    those of a `TaughtRoute`, summed over `parts`.
    """

    route: str
    db_dir: Path
    parts: tuple[TaughtRoute, ...]
    junctions: tuple[FoundJunction, ...]
    true_pairs: tuple[tuple[str, str, tuple[float, float]], ...]
    wall_s: float
    attempts: int = 1

    def part(self, route: str) -> TaughtRoute:
        for p in self.parts:
            if p.route == route:
                return p
        raise KeyError(f"route {route!r} is not in the taught network")

    @property
    def length_m(self) -> float:
        return sum(p.length_m for p in self.parts)

    @property
    def sim_s(self) -> float:
        return sum(p.sim_s for p in self.parts)

    @property
    def references(self) -> int:
        return sum(p.references for p in self.parts)


# ------------------------------------------------------------------------------ teaching


def teach_network(config: StackConfig, routes: Sequence[str] = NETWORK_ROUTES) -> TaughtNetwork:
    """Teach `routes` into one database, then wait for the junction scans (retried, as
    `closed_loop.teach_route`, when the hardware layer fails)."""
    from server.services.errors import HardwareUnavailable

    for attempt in range(1, TEACH_ATTEMPTS + 1):
        try:
            return replace(_teach_network_once(config, routes), attempts=attempt)
        except HardwareUnavailable:
            if attempt == TEACH_ATTEMPTS:
                raise
    raise AssertionError("unreachable")


def _teach_network_once(config: StackConfig, routes: Sequence[str]) -> TaughtNetwork:
    db_dir = config.db_root / f"teach-{NETWORK}"
    if db_dir.exists():
        shutil.rmtree(db_dir)
    started = time.monotonic()
    runtime = make_runtime(config, db_dir, condition=sim_condition(TEACH_CONDITION))
    try:
        parts = tuple(teach_on(runtime, config, r, db_dir, time.monotonic()) for r in routes)
        if not runtime.junctions.wait_scans(SCAN_WAIT_S):
            raise RuntimeError(f"the junction scans took more than {SCAN_WAIT_S:g} s")
        world = _sim(runtime).world
        waypoints = {r: np.asarray(world.routes[r].waypoints, dtype=np.float64) for r in routes}
        pairs = true_junctions(waypoints)
        found = [
            (record.id, placed(record, parts, pairs)) for record in runtime.junctions.in_force()
        ]
        left_out = [
            replace(placed(_record(c), parts, pairs), left_out_m=c.residual_m)
            for c in runtime.junctions.rejected
        ]
        if REMOVE_WRONG_JUNCTIONS:
            for junction_id, junction in found:
                if not junction.right:  # as the operator would: DELETE /api/junctions/{id}
                    runtime.junctions.remove(junction_id)
    finally:
        runtime.close()
    junctions = tuple(replace(j, removed=REMOVE_WRONG_JUNCTIONS and not j.right) for _, j in found)
    return TaughtNetwork(
        NETWORK, db_dir, parts, junctions + tuple(left_out), pairs, time.monotonic() - started
    )


def _record(checked: Checked) -> JunctionRecord:
    """A junction the map check left out, as the record it would have been."""
    j = checked.junction
    return JunctionRecord(
        j.id, j.route_a, j.distance_a_m, j.route_b, j.distance_b_m, j.relative_heading_deg,
        checked.trust, "scan", 0.0,
    )  # fmt: skip


def placed(
    record: JunctionRecord,
    parts: Sequence[TaughtRoute],
    pairs: Sequence[tuple[str, str, tuple[float, float]]],
) -> FoundJunction:
    """Junction `record` placed by the ground truth of the taught `parts`, with the true
    meeting of its two routes (of `pairs`) nearest to it."""
    names = {p.route_id: p.route for p in parts}
    by_name = {p.route: p for p in parts}
    a, b = names[record.route_a], names[record.route_b]
    ta = truth_at(by_name[a].taught_path, record.distance_a_m)
    tb = truth_at(by_name[b].taught_path, record.distance_b_m)
    mid = ((ta[0] + tb[0]) / 2, (ta[1] + tb[1]) / 2)
    near = [p for ra, rb, p in pairs if {ra, rb} == {a, b}] or [p for _, _, p in pairs]
    best = min(near, key=lambda p: math.dist(p, mid)) if near else None
    error = math.dist(best, mid) if best is not None else math.nan
    return FoundJunction(
        a, record.distance_a_m, b, record.distance_b_m, record.relative_heading_deg,
        record.confidence, ta, tb, best, error,
    )  # fmt: skip


def true_junctions(
    routes: dict[str, NDArray[np.float64]], tolerance_m: float = 0.5
) -> tuple[tuple[str, str, tuple[float, float]], ...]:
    """Where the world's routes meet: (route a, route b, (x, y)) for each pair where one's
    start or end lies within `tolerance_m` of the other's polyline (`routes`: name ->
    (N, 2) waypoints)."""
    out: list[tuple[str, str, tuple[float, float]]] = []
    names = list(routes)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            ends = [routes[a][0], routes[a][-1], routes[b][0], routes[b][-1]]
            for k, p in enumerate(ends):
                other = routes[b] if k < 2 else routes[a]
                if _distance_to_polyline(p, other) <= tolerance_m:
                    q = (round(float(p[0]), 2), round(float(p[1]), 2))
                    if not any(ra == a and rb == b and math.dist(q, x) < 1.0 for ra, rb, x in out):
                        out.append((a, b, q))
    return tuple(out)


def _distance_to_polyline(p: NDArray[np.float64], line: NDArray[np.float64]) -> float:
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(
        np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1
    )
    return float(np.min(np.hypot(*(a + t[:, None] * ab - p).T)))


def truth_at(path: TaughtPath, distance_m: float) -> tuple[float, float]:
    """The true taught position (m) at route distance `distance_m` (the navigator's axis)."""
    s = float(path.to_path_s([distance_m])[0])
    return float(np.interp(s, path.s_m, path.xy[:, 0])), float(
        np.interp(s, path.s_m, path.xy[:, 1])
    )


def junctions_markdown(network: TaughtNetwork) -> str:
    """The junctions found, by the ground truth, and which true meeting of routes each is."""

    def xy(p: tuple[float, float] | None) -> str:
        return "–" if p is None else f"({p[0]:.2f}, {p[1]:.2f})"

    rows = [
        [
            f"{j.route_a} {j.distance_a_m:.1f}", f"{j.route_b} {j.distance_b_m:.1f}",
            f"{j.relative_heading_deg:.1f}", f"{j.confidence:.2f}", xy(j.truth_a),
            xy(j.truth_b), fmt(100 * j.gap_m, 0), xy(j.true_junction), fmt(100 * j.error_m, 0),
            _verdict(j),
        ]
        for j in network.junctions
    ]  # fmt: skip
    header = [
        "route A at (m)", "route B at (m)", "heading A-B (deg)", "confidence",
        "A's true position", "B's true position", "gap (cm)", "true junction", "off it (cm)",
        "right",
    ]  # fmt: skip
    missed = [
        f"{a}/{b} at ({p[0]:g}, {p[1]:g})"
        for a, b, p in network.true_pairs
        if not any(
            {j.route_a, j.route_b} == {a, b} and j.right and j.left_out_m is None
            for j in network.junctions
        )
    ]
    tail = (
        "Every true meeting of two routes was found."
        if not missed
        else ("Not found: " + ", ".join(missed) + ".")
    )
    return "Junctions found by the scans:\n\n" + markdown_table(header, rows) + "\n\n" + tail


def _verdict(j: FoundJunction) -> str:
    mark = "✔" if j.right else "✘"
    if j.left_out_m is not None:
        return f"{mark} left out by the map check (ends {j.left_out_m:.0f} m apart on the map)"
    return mark + (" (removed)" if j.removed else "")


# ------------------------------------------------------------------------------ missions


def run_mission(
    config: StackConfig, network: TaughtNetwork, experiment: Experiment
) -> ExperimentResult:
    """Drive `experiment`'s mission on a copy of the taught network and measure it."""
    mission = experiment.mission
    if mission is None:
        raise ValueError(f"{experiment.key} is no mission")
    db_dir = _worker_db(config, network)  # type: ignore[arg-type]  # route and db_dir
    started = time.monotonic()
    condition = sim_condition(experiment.condition)
    runtime = make_runtime(config, db_dir, condition=condition)
    start = network.part(mission.start_route)
    goal = network.part(mission.goal_route)
    goal_d = float(np.interp(mission.goal_m, goal.path_s_m, goal.odometric_s_m))
    max_s = MISSION_EXTRA_S + MISSION_S_PER_M * network.length_m
    try:
        sim = _sim(runtime)
        runtime.sim_reset(*pose_on_path(start, mission.start_m), condition)
        for part in network.parts:  # the localisation indexes, built before the steps
            runtime.localise(part.route_id)
        runtime.network.locate()
        clock = runtime.hardware.clock
        with sim.scripted() as steps, ThreadPoolExecutor(1) as pool:
            steps.step()  # a frame at the start, at the restarted time
            t0 = clock.now()
            planned = pool.submit(
                runtime.missions.start, goal=(goal.route_id, goal_d), method=experiment.method
            )
            mission_id = drive_mission(steps, runtime, sim, planned, max_s=max_s)
            sim_s = clock.now() - t0
        info = runtime.missions.get(mission_id)
        if info.state == "running":
            info = runtime.missions.stop(mission_id)
        truth = sim.truth()
    finally:
        runtime.close()
    names = {p.route_id: p.route for p in network.parts}
    with RouteStore.open_in(db_dir) as store:
        legs = []
        for leg in info.plan:
            part = network.part(names[leg.route_id])
            samples: list[Any] = []
            length, turn = math.nan, math.nan
            state, reason = leg.state, None
            if leg.run_id is not None:
                run = store.run(leg.run_id)
                samples = store.run_samples(leg.run_id, images=False)
                length = store.reference_set(run.reference_set_id, entries=False).length_m
                turn = float(run.info.get("turn_deg", math.nan))
                state, reason = run.state, run.stop_reason
                if not config.keep_recordings:
                    store.drop_run_samples(leg.run_id)
            legs.append(
                measure_leg(
                    part, leg.direction, leg.from_m, leg.to_m, samples,
                    route_length_m=length, spacing_m=experiment.waypoint_spacing_m,
                    run_id=leg.run_id, state=state, stop_reason=reason, turn_deg=turn,
                )
            )  # fmt: skip
    goal_xy = truth_at(goal.taught_path, goal_d)
    return mission_result(
        experiment,
        legs,
        state=info.state,
        stop_reason=info.stop_reason,
        progress=info.progress,
        goal_error_m=math.hypot(truth.x_m - goal_xy[0], truth.y_m - goal_xy[1]),
        service_metrics=info.metrics,
        names=[names[g.route_id] for g in info.plan],
        wall_s=time.monotonic() - started,
        sim_s=sim_s,
    )


def drive_mission(
    steps: Stepper,
    runtime: Runtime,
    sim: SimHardware,
    planned: Future[MissionInfo],
    *,
    max_s: float,
) -> int:
    """Step the simulator until the mission `planned` (being started on another thread)
    has ended and the robot is at rest, or `max_s` of simulated time (`MAX_RUN_WALL_S` of
    wall time) have passed; its id. While a run is active or the robot moves, every step
    at once; while the mission is planned or hands over between legs (localising on the
    next route, starting its run), one step every `HANDOVER_STEP_S` of wall time: the robot
    stands still and its status packets keep the driver's link alive."""
    clock = runtime.hardware.clock
    end = clock.now() + max_s
    wall_end = time.monotonic() + MAX_RUN_WALL_S
    mission_id: int | None = None
    while clock.now() < end and time.monotonic() < wall_end:
        if mission_id is None and planned.done():
            mission_id = planned.result().id  # a refusal raises here
        if runtime.mode() == "repeating" or sim.model.moving:
            steps.step()
            continue
        if mission_id is not None and runtime.missions.get(mission_id).state != "running":
            break
        time.sleep(HANDOVER_STEP_S)
        steps.step()
    return mission_id if mission_id is not None else planned.result(timeout=60.0).id


def measure_leg(
    part: TaughtRoute,
    direction: str,
    from_m: float,
    to_m: float,
    samples: Sequence[Any],
    *,
    route_length_m: float,
    spacing_m: float,
    run_id: int | None,
    state: str,
    stop_reason: str | None,
    turn_deg: float = math.nan,
) -> tuple[LegResult, NDArray[np.float64]]:
    """One leg's errors against its part of the taught path, and the |lateral| (m) of each
    of its steps (pure given the inputs). A reverse leg is measured on the reverse route's
    axis (`reversed_path` over `route_length_m`)."""
    with_truth = [s for s in samples if s.truth is not None]
    empty = np.empty(0)
    none = LegResult(
        part.route, direction, from_m, to_m, run_id, state, stop_reason, None,
        WaypointErrors(empty, empty, empty), turn_deg=turn_deg,
    )  # fmt: skip
    if len(with_truth) < 2:
        return none, empty
    path = part.taught_path
    a, b = from_m, to_m
    if direction == "reverse":
        path = reversed_path(path, route_length_m)
        a, b = route_length_m - from_m, route_length_m - to_m
    span = path.between(a, b)
    length = span.length_m
    margin = LEG_EXTENSION_M
    leg_path = extended(span, margin)
    xy = np.array([[s.truth.x_m, s.truth.y_m] for s in with_truth])
    est = np.array([s.distance_m for s in with_truth])
    errors = path_errors(
        leg_path, xy, est, completed=state == "completed", spacing_m=spacing_m, settle_m=margin
    )
    wp = errors.waypoints
    inside = wp.s_m <= margin + length + 1e-6
    lateral = np.abs(errors.profile.lateral_m)
    found = errors.samples
    leg = replace(
        none,
        samples=every_step(lateral, found.turn_exit_max_cm, found.turns),
        waypoints=WaypointErrors(wp.s_m[inside] - margin, wp.lateral_m[inside], wp.along_m[inside]),
        end_error_m=float(math.dist(xy[-1], point_at(leg_path.xy, margin + length))),
    )
    return leg, np.abs(errors.profile.lateral_m)


def extended(path: TaughtPath, margin_m: float) -> TaughtPath:
    """`path` continued straight for `margin_m` (m) before its start and after its end
    (along the chords of its first and last half metre), its route distances likewise."""
    xy, length = path.xy, path.length_m
    chord = min(0.5, length)
    ends = point_at(xy, np.array([0.0, chord, length - chord, length]))
    head, tail = ends[1] - ends[0], ends[3] - ends[2]
    head /= max(float(np.hypot(*head)), 1e-12)
    tail /= max(float(np.hypot(*tail)), 1e-12)
    out = np.vstack([xy[0] - margin_m * head, xy, xy[-1] + margin_m * tail])
    d = path.route_distance_m
    dist = np.concatenate([[d[0] - margin_m], d, [d[-1] + margin_m]])
    return TaughtPath(out, arclength(out), dist)


def every_step(lateral_m: NDArray[np.float64], turn_exit_max_cm: float, turns: int) -> SampleErrors:
    """`SampleErrors` of |`lateral_m`| over every step, none left out."""
    max_cm, avg_cm, p95_cm = lateral_figures(lateral_m * 100.0)
    return SampleErrors(max_cm, avg_cm, p95_cm, int(lateral_m.size), 0.0, turn_exit_max_cm, turns)


def mission_result(
    experiment: Experiment,
    legs: Sequence[tuple[LegResult, NDArray[np.float64]]],
    *,
    state: str,
    stop_reason: str | None,
    progress: float,
    goal_error_m: float,
    service_metrics: dict[str, Any],
    names: Sequence[str],
    wall_s: float,
    sim_s: float,
) -> ExperimentResult:
    """The `ExperimentResult` of a mission from its measured legs (pure)."""
    mission = experiment.mission
    assert mission is not None
    measured = [g for g, _ in legs]
    if not measured:
        result = failed_result(experiment, stop_reason or "the mission had no legs")
        return replace(result, state=state, service_metrics=service_metrics, wall_s=wall_s)
    lateral = np.concatenate([lat for _, lat in legs])
    exits = [g.samples.turn_exit_max_cm for g in measured if g.samples is not None]
    finite = [e for e in exits if math.isfinite(e)]
    turns = sum(g.samples.turns for g in measured if g.samples is not None)
    every = every_step(lateral, max(finite, default=math.nan), turns) if lateral.size else None
    offsets = np.cumsum([0.0] + [abs(g.to_m - g.from_m) for g in measured[:-1]])
    waypoints = WaypointErrors(
        np.concatenate([g.waypoints.s_m + o for g, o in zip(measured, offsets, strict=True)]),
        np.concatenate([g.waypoints.lateral_m for g in measured]),
        np.concatenate([g.waypoints.along_m for g in measured]),
    )
    plan = tuple((n, g.direction) for n, g in zip(names, measured, strict=True))
    service_goal = service_metrics.get("goal_error_m")
    outcome = MissionResult(
        plan_as_expected=plan == mission.expected,
        legs=tuple(measured),
        goal_error_m=goal_error_m,
        service_goal_error_m=math.nan if service_goal is None else float(service_goal),
        handovers=sum(g.run_id is not None for g in measured[1:]),
    )
    return ExperimentResult(
        experiment,
        state == "completed" and goal_error_m <= END_TOLERANCE_M,
        state,
        float(progress),
        stop_reason,
        waypoints,
        end_error_m=goal_error_m,
        wall_s=wall_s,
        sim_s=sim_s,
        service_metrics=service_metrics,
        samples=every,
        mission=outcome,
    )
