"""Closed-loop experiments through the full stack below the API.

Each run builds a `Runtime` on `SimHardware` (sim camera + simulated robot served over ARCOS
and driven by the real P3-AT driver), with its own route database, and uses only the
services facade: `sim_reset`, `teach_start`/`teach_stop` (driven by the scripted operator),
`select_references`, `start_run`/`get_run`. Ground truth comes back from the store (the
teaching frames and run samples carry the simulator's true pose). Teaching and each run
happen in scripted steps (`SimHardware.scripted`): the operator's commands and the run's
start land on the same simulated steps on every invocation, so a seed gives one result.

Process model: routes are taught first (one job per route, in parallel), each into its own
database ``<db_root>/teach-<route>``. Then every run is a job; a worker process copies the
teaching database once per route into ``<db_root>/w<pid>-<host>-<route>`` (the store marks
runs of other processes "interrupted" when it opens, so databases are never shared between
processes) and builds a fresh `Runtime` for each run. The jobs go through a
`server.eval.parallel.JobRunner`: local worker processes or Ray tasks; on a cluster of
several machines `db_root` must be a folder every node mounts at the same path.
"""

from __future__ import annotations

import math
import os
import shutil
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from core.params import NavParams, SteeringParams
from server.config import RealismName
from server.eval.experiments import (
    ADAPTIVE_SUFFIX,
    NETWORK,
    NO_DISTURBANCE,
    TEACH_CONDITION,
    Condition,
    Disturbance,
    Experiment,
    OdometryCorruption,
    is_experience_route,
    route_terrain,
    routes_needed,
    world_route,
)
from server.eval.parallel import JobRunner, map_jobs
from server.eval.progress import Progress
from server.eval.report import Section
from server.eval.results import END_TOLERANCE_M, ExperimentResult, Trace, failed_result
from server.services.metrics import (
    TaughtPath,
    path_errors,
    reversed_path,
    route_distances_m,
    taught_path,
)
from server.store.db import RouteStore

if TYPE_CHECKING:
    from server.eval.missions_eval import TaughtNetwork
    from server.services.runtime import Runtime
    from server.sim.hardware import SimHardware

#: The paper's reference selection (35 cm / 5 deg).
MAX_SEPARATION_M = 0.35
MAX_ROTATION_DEG = 5.0


@dataclass(frozen=True, slots=True)
class StackConfig:
    """How to build each process's simulator stack.

    Attributes
    ----------
    world, seed : simulator world and its seed.
    time_scale : simulated seconds per wall second.
    db_root : folder for the per-process route databases.
    keep_recordings : keep every run's recorded steps (frames and diagnostics, ~0.35 GB
        per km of repeat); otherwise each run keeps only its record (state, stop reason,
        metrics) once its ground-truth errors are measured.
    teach_length_m : teach (and so repeat) only the first this many metres of each route
        (m; None: the whole route). For smoke tests.
    realism : simulator preset (`server.sim.realism`), for teaching and repeating alike.
    """

    world: str
    seed: int
    time_scale: float
    db_root: Path
    keep_recordings: bool = True
    teach_length_m: float | None = None
    realism: RealismName = "easy"


@dataclass(frozen=True, slots=True)
class TaughtRoute:
    """A route taught through the services, with its ground truth.

    Attributes
    ----------
    route : world route name.
    db_dir : the teaching database folder (a `routes_db`).
    route_id : id in that database.
    path_xy : (N, 2) true positions of the teaching frames (stationary repeats dropped).
    path_s_m : (N,) true arclength along `path_xy`.
    odometric_s_m : (N,) the navigator's route distance (teaching odometry) at the same
        frames (`server.services.metrics.TaughtPath`).
    length_m : route length reported by the services (odometric).
    frames, references, reference_bytes : teaching and selection counts.
    wall_s, sim_s : how long teaching took.
    kept : the runs kept as its experiences: their conditions, with ", " and the disturbance
        after a disturbed one's (`server.eval.experiences_eval`).
    """

    route: str
    db_dir: Path
    route_id: int
    path_xy: NDArray[np.float64]
    path_s_m: NDArray[np.float64]
    odometric_s_m: NDArray[np.float64]
    length_m: float
    frames: int
    references: int
    reference_bytes: int
    wall_s: float
    sim_s: float
    attempts: int = 1
    kept: tuple[str, ...] = ()

    @property
    def taught_path(self) -> TaughtPath:
        return TaughtPath(self.path_xy, self.path_s_m, self.odometric_s_m)

    @property
    def parts(self) -> tuple[TaughtRoute, ...]:
        """The routes taught (this one; a `TaughtNetwork` has several)."""
        return (self,)

    def waypoints(self, spacing_m: float) -> NDArray[np.float64]:
        return self.taught_path.waypoints(spacing_m)


# ------------------------------------------------------------------------------ stack


def make_runtime(
    config: StackConfig,
    db_dir: Path,
    *,
    condition: str,
    corruption: OdometryCorruption | None = None,
    occluders: str = "none",
    disturbance: Disturbance = NO_DISTURBANCE,
    path_xy: NDArray[np.float64] | None = None,
    terrain: float | None = None,
) -> Runtime:
    """A started `Runtime` on `SimHardware` with its own database at `db_dir`.

    The caller places the robot (`Runtime.sim_reset`) on the route start; `corruption`
    becomes the simulated robot's wheel-radius error (extra slip and a wrong wheel radius
    give the same odometry error: the encoders count rim travel the ground did not give)
    and its rough-ground slip,
    `occluders` the renderer's dynamic occluders. A `disturbance` other than none builds
    `server.eval.disturbed_sim.DisturbedSim` (its people stand beside `path_xy`, the taught
    path); ``runtime.hardware.sim.measured`` then says what it measured of it. `terrain`
    sets the ground's terrain amplitude (`route_terrain`; None: the preset's).
    """
    from server.assembly import build_runtime
    from server.config import RobotSettings, Settings, SimSettings
    from server.hardware import hardware_from_sim
    from server.sim.hardware import SimHardware

    robot = RobotSettings()
    model_kwargs: dict[str, Any] = {}
    if corruption is not None and not corruption.is_identity:
        left, right = corruption.encoder_scale()
        model_kwargs["wheel_radius_error"] = (left - 1.0, right - 1.0)
        model_kwargs["rough_slip"] = corruption.rough_slip
    sim_kwargs: dict[str, Any] = {
        "world_name": config.world,
        "seed": config.seed,
        "condition": condition,
        "time_scale": config.time_scale,
        "occluders": occluders,
        "model_kwargs": model_kwargs,
        "realism": config.realism,
    }
    if terrain is not None:
        sim_kwargs["terrain_amplitude"] = terrain
    nav_params = None
    if disturbance == NO_DISTURBANCE:
        sim: SimHardware = SimHardware(**sim_kwargs)
    else:
        from server.eval.disturbed_sim import DisturbedSim

        speed = disturbance.speed_mps
        if speed is not None:
            robot = RobotSettings(max_speed_mps=max(robot.max_speed_mps, speed))
            nav_params = speed_params(speed)
        features: dict[str, Any] = dict(disturbance.sim_features())
        sim = DisturbedSim(
            **sim_kwargs,
            **features,  # a TypeError where the simulator lacks one (`sweeps.missing_feature`)
            **_crowd_kwargs(config, condition, disturbance.occlusion, path_xy),
            exposure_stops=disturbance.exposure_stops,
            max_speed_mps=robot.max_speed_mps if speed is not None else None,
        )
    settings = Settings(
        hardware="sim",
        routes_db=db_dir,
        robot=robot,
        sim=SimSettings(
            world=config.world, condition=condition, seed=config.seed, realism=config.realism
        ),
    )
    hardware = hardware_from_sim(sim)
    runtime = build_runtime(settings, hardware=hardware, nav_params=nav_params)
    try:
        runtime.start()
    except BaseException:
        runtime.close()
        raise
    return runtime


def speed_params(speed_mps: float) -> NavParams:
    """The paper's parameters with `speed_mps` on straights and the paper's turn / straight
    ratio (0.45 / 0.60) of it in sharp turns."""
    base = SteeringParams()
    steering = replace(
        base,
        v_straight_mps=speed_mps,
        v_turn_mps=speed_mps * base.v_turn_mps / base.v_straight_mps,
    )
    return NavParams(steering=steering)


def _crowd_kwargs(
    config: StackConfig, condition: str, occlusion: float, path_xy: NDArray[np.float64] | None
) -> dict[str, Any]:
    """`DisturbedSim` arguments for people covering `occlusion` of the panorama."""
    if not occlusion:
        return {}
    if path_xy is None:
        raise ValueError("an occlusion disturbance needs the taught path")
    from server.data import SIM_CAMERA_FILE
    from server.eval.disturbed_sim import CoverageScene
    from server.formats import read_camera_model
    from server.sim.realism import realism
    from server.sim.world import build_world

    world = build_world(config.world, seed=config.seed, indoor=realism(config.realism).indoor)
    camera = read_camera_model(SIM_CAMERA_FILE)
    scene = CoverageScene(world, camera, condition, config.seed)
    people, covered = scene.people_covering(path_xy, occlusion)
    return {"world": world, "extra_people": people, "measured": {"occlusion": covered}}


def sim_condition(condition: Condition) -> str:
    """The simulator's name for a paper condition (presets, or synthesised for other times)."""
    from server.sim.conditions import condition as lookup

    return lookup(condition.name).name


def _sim(runtime: Runtime) -> SimHardware:
    from server.sim.hardware import SimHardware

    sim = runtime.hardware.sim
    if not isinstance(sim, SimHardware):
        raise RuntimeError("the eval needs simulator hardware")
    return sim


def _world(runtime: Runtime) -> Any:
    return _sim(runtime).world


def _start_pose(runtime: Runtime, route: str) -> tuple[float, float, float]:
    pose = _world(runtime).routes[world_route(route)].start_pose
    return pose.x_m, pose.y_m, math.degrees(pose.theta_rad)


def _experiment_start(
    runtime: Runtime, taught: TaughtRoute, experiment: Experiment
) -> tuple[float, float, float]:
    """Where `experiment` puts the robot (x_m, y_m, theta_deg): the route's start, or the
    true taught path at `start_m` (the end for a reverse run), facing the way it was
    taught there."""
    at = experiment.start_m
    if at is None and experiment.direction == "forward":
        return _start_pose(runtime, taught.route)
    return pose_on_path(taught, float(taught.path_s_m[-1]) if at is None else at)


def pose_on_path(taught: TaughtRoute, at_m: float) -> tuple[float, float, float]:
    """(x_m, y_m, theta_deg) on the true taught path `at_m` (m of arclength, clipped to its
    end) along it, facing the way it was taught there."""
    s = taught.path_s_m
    at = min(float(at_m), float(s[-1]))
    x, y = (float(np.interp(at, s, taught.path_xy[:, k])) for k in (0, 1))
    behind = np.array([np.interp(max(at - 0.5, 0.0), s, taught.path_xy[:, k]) for k in (0, 1)])
    ahead = np.array([np.interp(min(at + 0.5, s[-1]), s, taught.path_xy[:, k]) for k in (0, 1)])
    dx, dy = ahead - behind
    return x, y, math.degrees(math.atan2(dy, dx))


# ------------------------------------------------------------------------------ teaching


#: Attempts before a teaching run or a repeat that lost the robot link counts as failed.
#: The driver's link watchdog is wall-clock (0.5 s) while the simulator's time stops while
#: the services loop processes a frame, so a badly overloaded machine can starve the SIP
#: stream; such an infrastructure failure is retried (and counted) rather than reported as
#: a navigation failure. Navigation stops (localisation lost, ...) are never retried.
TEACH_ATTEMPTS = 3
RUN_ATTEMPTS = 2
LINK_LOST = "robot link lost"
#: Stop reasons of the hardware layer (a repeat that stopped with one is retried): the link
#: lost during a run, or the driver without a status packet when a mission's leg starts.
INFRASTRUCTURE_STOPS = (LINK_LOST, "robot not available")


def teach_route(config: StackConfig, route: str) -> TaughtRoute:
    """Teach `route` at 12:37 sunny by the scripted operator and select references.

    Retries (up to `TEACH_ATTEMPTS`) when the hardware layer fails (robot link lost).
    """
    from server.services.errors import HardwareUnavailable

    for attempt in range(1, TEACH_ATTEMPTS + 1):
        try:
            return replace(_teach_once(config, route), attempts=attempt)
        except HardwareUnavailable:
            if attempt == TEACH_ATTEMPTS:
                raise
    raise AssertionError("unreachable")


def route_head(waypoints: NDArray[np.float64], length_m: float | None) -> NDArray[np.float64]:
    """(M, 2) the first `length_m` metres of the (N, 2) polyline `waypoints` (all of it
    for None or a longer length)."""
    if length_m is None:
        return waypoints
    if not length_m > 0:
        raise ValueError(f"length_m must be > 0, got {length_m}")
    seg = np.hypot(*np.diff(waypoints, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if length_m >= cum[-1]:
        return waypoints
    i = int(np.searchsorted(cum, length_m, side="right"))  # first vertex beyond length_m
    f = (length_m - cum[i - 1]) / seg[i - 1]
    end = waypoints[i - 1] + f * (waypoints[i] - waypoints[i - 1])
    return np.vstack([waypoints[:i], end[None, :]])


def teaching_runtime(config: StackConfig, route: str) -> tuple[Runtime, Path, float]:
    """A fresh runtime for teaching `route` (its database folder emptied first), its folder
    and the wall clock when the job began (for `TaughtRoute.wall_s`)."""
    db_dir = config.db_root / f"teach-{route}"
    if db_dir.exists():
        shutil.rmtree(db_dir)
    started = time.monotonic()
    runtime = make_runtime(
        config, db_dir, condition=sim_condition(TEACH_CONDITION), terrain=route_terrain(route)
    )
    return runtime, db_dir, started


def _teach_once(config: StackConfig, route: str) -> TaughtRoute:
    runtime, db_dir, started = teaching_runtime(config, route)
    try:
        return teach_on(runtime, config, route, db_dir, started)
    finally:
        runtime.close()


def teach_on(
    runtime: Runtime, config: StackConfig, route: str, db_dir: Path, started: float
) -> TaughtRoute:
    """Teach `route` on an open `runtime` (its database at `db_dir`) at 12:37 sunny by the
    scripted operator and select references (`started`: wall clock when the job began)."""
    from server.eval.scripted import drive_polyline

    condition = sim_condition(TEACH_CONDITION)
    clock = runtime.hardware.clock
    runtime.sim_reset(*_start_pose(runtime, route), condition)
    # the operator's commands land on the same simulated steps on every invocation
    with _sim(runtime).scripted() as steps:
        t0 = clock.now()
        route_id = runtime.teach_start(route)
        points = route_head(
            _world(runtime).routes[world_route(route)].waypoints, config.teach_length_m
        )
        drive_polyline(runtime, points, wait=steps.sleep)
        sim_s = clock.now() - t0
    taught = runtime.teach_stop()
    refs = (
        runtime.select_references(route_id, mode="adaptive")
        if route.endswith(ADAPTIVE_SUFFIX)
        else runtime.select_references(route_id, MAX_SEPARATION_M, MAX_ROTATION_DEG)
    )
    frames = runtime.store.teach_frames(route_id, images=False)
    first_reference = runtime.store.reference_set(refs.reference_set_id).entries[0]
    # the route distance axis starts at the first reference (Route.profile_distance_m)
    d0 = -float(first_reference.distance_m)
    path = taught_path(frames.truth, route_distances_m(frames.wheels, d0))
    if path is None:
        raise RuntimeError(f"teaching {route} recorded no ground-truth path")
    return TaughtRoute(
        route=route,
        db_dir=db_dir,
        route_id=route_id,
        path_xy=path.xy,
        path_s_m=path.s_m,
        odometric_s_m=path.route_distance_m,
        length_m=float(taught.length_m),
        frames=int(taught.frames),
        references=int(refs.count),
        reference_bytes=int(refs.bytes),
        wall_s=time.monotonic() - started,
        sim_s=float(sim_s),
    )


# ------------------------------------------------------------------------------ runs

_WORKER_DBS: dict[tuple[str, str], Path] = {}


def _worker_db(config: StackConfig, taught: TaughtRoute) -> Path:
    """This process's copy of the teaching database (made once per route)."""
    key = (str(config.db_root), taught.route)
    if key not in _WORKER_DBS:
        host = socket.gethostname()
        if not taught.db_dir.is_dir():
            raise FileNotFoundError(
                f"the teaching database {taught.db_dir} is not on this machine ({host}): "
                "on a cluster of several machines, --out must be a folder that every node "
                "mounts at the same path"
            )
        target = config.db_root / f"w{os.getpid()}-{host}-{taught.route}"
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(taught.db_dir, target)
        _WORKER_DBS[key] = target
    return _WORKER_DBS[key]


#: Wall-clock cap on one run whatever the simulated time (a stuck simulator).
MAX_RUN_WALL_S = 1800.0


def expected_sim_s(taught: TaughtRoute, speed_mps: float = 0.45) -> float:
    """A generous simulated duration for one repeat."""
    return taught.length_m / speed_mps + 30.0


def run_experiment(
    config: StackConfig, taught: TaughtRoute | TaughtNetwork, experiment: Experiment
) -> ExperimentResult:
    """Repeat `taught` under `experiment` and measure it against the ground truth (a
    mission: `server.eval.missions_eval.run_mission` on the taught network).

    A run stopped because the robot link was lost, or that could not start because the
    hardware layer failed (`HardwareUnavailable`: the driver not connected yet on an
    overloaded machine), is repeated (up to `RUN_ATTEMPTS`).
    """
    from server.services.errors import HardwareUnavailable

    once: Callable[[StackConfig, Any, Experiment], ExperimentResult] = _run_once
    if experiment.mission is not None:
        from server.eval.missions_eval import run_mission

        once = run_mission
    for attempt in range(1, RUN_ATTEMPTS + 1):
        try:
            result = once(config, taught, experiment)
        except HardwareUnavailable:
            if attempt == RUN_ATTEMPTS:
                raise
            continue
        result = replace(result, attempts=attempt)
        reason = result.stop_reason or ""  # a mission's: "leg k of n (route r): <the run's>"
        if not any(stop in reason for stop in INFRASTRUCTURE_STOPS):
            break
    return result


def _run_once(config: StackConfig, taught: TaughtRoute, experiment: Experiment) -> ExperimentResult:
    db_dir = _worker_db(config, taught)
    started = time.monotonic()
    condition = sim_condition(experiment.condition)
    disturbance = experiment.disturbance
    runtime = make_runtime(
        config,
        db_dir,
        condition=condition,
        corruption=experiment.corruption,
        occluders=experiment.occluders,
        disturbance=disturbance,
        path_xy=taught.path_xy,
        terrain=route_terrain(experiment.route),
    )
    measured = dict(getattr(_sim(runtime), "measured", {}))
    speed = disturbance.speed_mps
    turn_speed = (speed_params(speed) if speed is not None else NavParams()).steering.v_turn_mps
    try:
        clock = runtime.hardware.clock
        start = disturbance.start_pose(*_experiment_start(runtime, taught, experiment))
        runtime.sim_reset(*start, condition)
        runtime.localise(taught.route_id)  # builds the route's localisation index
        with _sim(runtime).scripted() as steps:  # the same steps on every invocation
            steps.step()  # a frame at the start, at the restarted time
            t0 = clock.now()
            run_id = runtime.start_run(
                taught.route_id, method=experiment.method, direction=experiment.direction,
                experiences=experiment.experiences > 1,
            ).run_id
            steps.run_until(
                lambda: runtime.get_run(run_id).state != "running",
                max_s=2.0 * expected_sim_s(taught, turn_speed),
                wall_timeout_s=MAX_RUN_WALL_S,
            )
            sim_s = clock.now() - t0
        info = runtime.get_run(run_id)
        if info.state == "running":
            info = runtime.stop_run(run_id)
        if is_experience_route(experiment.route):
            measured["experiences"] = 1 + len(info.experiences)  # the teaching + those used
    finally:
        runtime.close()
    # read back once the runtime has closed: its writer has then committed every step and
    # the run's final record (wait_run reports the end before the store has it)
    with RouteStore.open_in(db_dir) as store:
        samples = store.run_samples(run_id, images=False)
        route_length_m = store.reference_set(
            store.run(run_id).reference_set_id, entries=False
        ).length_m
        if not config.keep_recordings:
            store.drop_run_samples(run_id)
    result = measure(
        taught,
        experiment,
        samples,
        state=info.state,
        stop_reason=info.stop_reason,
        service_metrics=info.metrics,
        wall_s=time.monotonic() - started,
        sim_s=sim_s,
        route_length_m=route_length_m,
    )
    return replace(result, measured=measured)


def measure(
    taught: TaughtRoute,
    experiment: Experiment,
    samples: Sequence[Any],
    *,
    state: str,
    stop_reason: str | None,
    service_metrics: dict[str, Any],
    wall_s: float,
    sim_s: float,
    route_length_m: float | None = None,
) -> ExperimentResult:
    """Ground-truth errors of one run from its recorded samples (pure given the inputs).
    A reverse run is measured against the taught path read from its end
    (`server.services.metrics.reversed_path`, on the axis of its route of
    `route_length_m`)."""
    with_truth = [s for s in samples if s.truth is not None]
    if len(with_truth) < 2:
        result = failed_result(experiment, f"run recorded {len(with_truth)} samples with truth")
        return ExperimentResult(
            experiment,
            False,
            state,
            0.0,
            stop_reason or result.stop_reason,
            result.waypoints,
            service_metrics=service_metrics,
            wall_s=wall_s,
            sim_s=sim_s,
        )
    t = np.array([s.t_s for s in with_truth])
    xy = np.array([[s.truth.x_m, s.truth.y_m] for s in with_truth])
    est_odo = np.array([s.distance_m for s in with_truth])
    path = taught.taught_path
    if experiment.direction == "reverse":
        if route_length_m is None:
            raise ValueError("a reverse run is measured on its route's length: none given")
        path = reversed_path(path, route_length_m)
    measured = path_errors(
        path,
        xy,
        est_odo,
        completed=state == "completed",
        spacing_m=experiment.waypoint_spacing_m,
    )
    profile = measured.profile
    length = measured.taught.length_m
    end_error = measured.end_error_m
    completed = measured.completed and end_error <= END_TOLERANCE_M
    progress = float(np.clip(profile.s_m[-1] / length, 0.0, 1.0)) if length > 0 else 0.0
    trace = Trace(t, xy, profile.s_m, profile.lateral_m, measured.estimate_s_m)
    return ExperimentResult(
        experiment,
        completed,
        state,
        progress,
        stop_reason,
        measured.waypoints,
        end_error_m=end_error,
        wall_s=wall_s,
        sim_s=sim_s,
        service_metrics=service_metrics,
        samples=measured.samples,
        trace=trace,
    )


# ------------------------------------------------------------------------------ jobs


def _teach_job(args: tuple[StackConfig, str]) -> TaughtRoute | TaughtNetwork:
    config, route = args
    if route == NETWORK:
        from server.eval.missions_eval import teach_network

        return teach_network(config)
    if is_experience_route(route):
        from server.eval.experiences_eval import teach_with_experiences

        return teach_with_experiences(config, route)
    return teach_route(config, route)


def _run_job(
    args: tuple[StackConfig, TaughtRoute | TaughtNetwork, Experiment],
) -> ExperimentResult:
    """`run_experiment`; a run that raises becomes a failed result here, in the worker: some
    services errors (`NotAtStart`) do not survive the pickle round trip to the parent, and
    a pool whose result cannot be unpickled breaks for every run."""
    try:
        return run_experiment(*args)
    except Exception as error:
        return failed_result(args[2], f"{type(error).__name__}: {error}")


def compact_worker_dbs(db_root: Path) -> None:
    """VACUUM the workers' databases (after `drop_run_samples` their free pages remain)."""
    for db_dir in sorted(db_root.glob("w*-*")):
        with RouteStore.open_in(db_dir) as store:
            store.vacuum()


def teach_routes(
    routes: Sequence[str],
    config: StackConfig,
    *,
    workers: int,
    progress: Progress,
    runner: JobRunner = map_jobs,
) -> tuple[dict[str, TaughtRoute | TaughtNetwork], dict[str, str]]:
    """Teach every route (one job each): ``({route: taught}, {route: why it failed})``."""
    teach_errors: dict[str, str] = {}

    def teach_failed(i: int, error: BaseException) -> TaughtRoute | TaughtNetwork | None:
        teach_errors[routes[i]] = f"teaching failed: {type(error).__name__}: {error}"
        progress.advance(f"teaching {routes[i]} FAILED: {error}")
        return None

    def report_taught(i: int, t: TaughtRoute | TaughtNetwork | None) -> None:
        if t is not None:
            progress.advance(f"taught {t.route}: {t.length_m:.0f} m, {t.references} refs")

    maybe_taught = runner(
        _teach_job,
        [(config, r) for r in routes],
        workers=max(1, min(workers, len(routes))),
        on_result=report_taught,
        on_error=teach_failed,
    )
    return {t.route: t for t in maybe_taught if t is not None}, teach_errors


def run_taught(
    experiments: Sequence[Experiment],
    taught: dict[str, TaughtRoute | TaughtNetwork],
    teach_errors: dict[str, str],
    config: StackConfig,
    *,
    workers: int,
    progress: Progress,
    runner: JobRunner = map_jobs,
) -> tuple[ExperimentResult, ...]:
    """Run every experiment on its taught route (in `experiments`' order); an experiment
    whose route could not be taught fails with the teaching error."""
    failed = [failed_result(e, teach_errors[e.route]) for e in experiments if e.route not in taught]
    if failed:  # their routes could not be taught: counted as done, in one line
        progress.advance(f"{len(failed)} runs without a taught route", n=len(failed))
    runnable = [e for e in experiments if e.route in taught]
    # longest routes first so the pool's tail is short
    runnable.sort(key=lambda e: -taught[e.route].length_m)
    jobs = [(config, taught[e.route], e) for e in runnable]

    def on_result(i: int, r: ExperimentResult) -> None:
        lat = r.lateral_cm
        progress.advance(
            f"{r.experiment.key} {'ok' if r.completed else 'FAIL'} "
            f"|x| avg {lat.avg:.1f} max {lat.max:.1f} cm"
        )

    ran = runner(
        _run_job,
        jobs,
        workers=workers,
        on_result=on_result,
        on_error=lambda i, e: failed_result(jobs[i][2], f"{type(e).__name__}: {e}"),
    )
    if not config.keep_recordings:
        compact_worker_dbs(config.db_root)
    by_key = {r.experiment.key: r for r in [*ran, *failed]}
    return tuple(by_key[e.key] for e in experiments)


def run_experiments(
    experiments: Sequence[Experiment],
    config: StackConfig,
    *,
    workers: int,
    progress: Progress,
    out_dir: Path,
    runner: JobRunner = map_jobs,
) -> tuple[Section, tuple[ExperimentResult, ...]]:
    """Teach every route needed, run every experiment, plot; returns the report section.

    `runner` runs the teaching and run jobs (default: `workers` local processes)."""
    from server.eval.trajectory_plots import closed_loop_figures

    routes = routes_needed(experiments)
    progress.total = len(experiments) + len(routes)
    taught, teach_errors = teach_routes(
        routes, config, workers=workers, progress=progress, runner=runner
    )
    taught_list = [part for t in taught.values() for part in t.parts]
    results = run_taught(
        experiments, taught, teach_errors, config, workers=workers, progress=progress,
        runner=runner,
    )  # fmt: skip
    figures = closed_loop_figures(results, taught, out_dir)
    data = {
        "taught_routes": [
            {
                "route": t.route,
                "length_m": round(t.length_m, 2),
                "frames": t.frames,
                "references": t.references,
                "reference_bytes": t.reference_bytes,
                "bytes_per_km": round(t.reference_bytes / max(t.length_m, 1e-9) * 1000.0),
                "teach_wall_s": round(t.wall_s, 1),
                "teach_sim_s": round(t.sim_s, 1),
                "teach_attempts": t.attempts,
                **({"kept": list(t.kept)} if t.kept else {}),
            }
            for t in taught_list
        ]
    }
    rows = [
        f"| {t.route} | {t.length_m:.1f} | {t.frames} | {t.references} | "
        f"{t.reference_bytes / max(t.length_m, 1e-9) * 1000 / 1e6:.1f} | {t.sim_s:.0f} | "
        f"{t.wall_s:.0f} |"
        for t in taught_list
    ]
    md = "\n".join(
        [
            "| route | length (m) | frames | references | MB/km | teach sim s | teach wall s |",
            "|---|---|---|---|---|---|---|",
            *rows,
        ]
    )
    network = taught.get(NETWORK)
    if network is not None:
        from server.eval.missions_eval import TaughtNetwork, junctions_markdown

        assert isinstance(network, TaughtNetwork)
        data["junctions"] = [j.to_json() for j in network.junctions]
        md += "\n\n" + junctions_markdown(network)
    return Section("Taught routes", md, tuple(figures), data), results
