"""Closed loop on the simulator, through the real P3-AT driver over ARCOS/TCP.

One module-scoped runtime teaches the ~50 m "short" route (with its sharp turn) by scripted
teleop at the teaching condition; the tests then repeat it from a start offset under other
lighting with pedestrians, trip every safety stop, and replay a recorded run.
Simulated time runs faster than real time (`SimClock`, governed to keep 10 Hz sim).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from core.params import NavParams
from core.types import Pose2D
from server.assembly import build_runtime
from server.config import Settings
from server.eval.scripted import drive_route
from server.hardware import hardware_from_sim
from server.services.models import RunInfo, StopCode
from server.services.params import ServiceParams
from server.services.replay import replay_run
from server.services.runtime import Runtime
from server.sim.conditions import TEACHING_CONDITION
from server.sim.hardware import SimHardware

pytestmark = pytest.mark.slow

TIME_SCALE = 50.0  # lockstep: as fast as the machine allows
REPEAT_CONDITION = "09:38-sunny"  # Table II, experiment 8: the paper's worst (21.5 cm max)
#: Waypoints (every 2 m) count from here on: at the first metres the 0.3 m start offset is
#: still being corrected (with the rear-parallax term it halves in ~2 m; the frontal
#: template alone needs ~9 m), so they measure the convergence, which the convergence test
#: asserts, not the route following. The paper's waypoints were ~10 m apart.
SETTLE_M = 4.0


@dataclass
class Taught:
    runtime: Runtime
    sim: SimHardware
    route_id: int
    frames: int
    length_m: float
    max_gap_m: float
    teach_wall_s: float
    teach_sim_s: float


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Taught]:
    db = tmp_path_factory.mktemp("closed_loop") / "routes_db"
    settings = Settings(hardware="sim", routes_db=Path(db))
    sim = SimHardware(condition=TEACHING_CONDITION, time_scale=TIME_SCALE)
    hardware = hardware_from_sim(sim)
    runtime = build_runtime(
        settings, hardware=hardware, params=ServiceParams(waypoint_settle_m=SETTLE_M)
    )
    runtime.start()
    try:
        route = sim.world.routes["short"]
        start = route.start_pose
        runtime.sim_reset(start.x_m, start.y_m, math.degrees(start.theta_rad), TEACHING_CONDITION)
        t0, w0 = sim.clock.now(), time.monotonic()
        route_id = runtime.teach_start("short")
        drive_route(runtime, route)
        progress = runtime.teach_progress()
        assert progress is not None
        gap = progress.max_gap_m
        summary = runtime.teach_stop()
        yield Taught(
            runtime=runtime,
            sim=sim,
            route_id=route_id,
            frames=summary.frames,
            length_m=summary.length_m,
            max_gap_m=gap,
            teach_wall_s=time.monotonic() - w0,
            teach_sim_s=sim.clock.now() - t0,
        )
    finally:
        runtime.close()


def start_pose(taught: Taught, lateral_m: float = 0.0, heading_deg: float = 0.0) -> Pose2D:
    s = taught.sim.world.routes["short"].start_pose
    c, si = math.cos(s.theta_rad), math.sin(s.theta_rad)
    return Pose2D(s.x_m - si * lateral_m, s.y_m + c * lateral_m, s.theta_rad)


def reset_to_start(
    taught: Taught, condition: str, lateral_m: float = 0.0, heading_deg: float = 0.0
) -> None:
    rt = taught.runtime
    p = start_pose(taught, lateral_m)
    rt.sim_reset(p.x_m, p.y_m, math.degrees(p.theta_rad) + heading_deg, condition)
    taught.sim.clock.sleep(0.5)  # let the camera's auto-gain settle


def ensure_references(taught: Taught) -> None:
    """Select the route's references (35 cm / 5 deg) unless an earlier test did."""
    rt = taught.runtime
    if rt.get_route(taught.route_id).reference_set_id is None:
        rt.select_references(taught.route_id, 0.35, 5.0)


def run_to_end(taught: Taught) -> RunInfo:
    """A ZK run of the taught route until it ends (stopped after 240 s wall if not)."""
    rt = taught.runtime
    run_id = rt.start_run(taught.route_id, "zk").run_id
    info = rt.wait_run(run_id, timeout_s=240.0)
    if info.state == "running":
        info = rt.stop_run(run_id)
    return info


def wait_until(predicate: Callable[[], bool], timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def assert_robot_stopped(taught: Taught, settle_s: float = 1.5) -> None:
    """The true robot stands still (within 1 cm over 1 s of simulated time) `settle_s`
    after the stop: 0.6 m/s at the 0.6 m/s^2 deceleration takes 1 s, plus the control
    period (0.2 s when idle) until the stop reaches the robot."""
    clock = taught.sim.clock
    clock.sleep(settle_s)  # deceleration
    a = taught.sim.truth()
    clock.sleep(1.0)
    b = taught.sim.truth()
    assert math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) < 0.01
    assert abs(b.theta_rad - a.theta_rad) < math.radians(0.5)


def test_teaching_recorded_densely(taught: Taught) -> None:
    rt = taught.runtime
    info = rt.get_route(taught.route_id)
    assert info.complete and info.frames == taught.frames
    assert 45.0 < info.length_m < 55.0
    assert taught.max_gap_m <= 0.07  # every frame while moving, at least every 7 cm
    frames = rt.store.teach_frames(taught.route_id, images=False)
    assert np.isfinite(frames.truth).all()
    end = taught.sim.world.routes["short"].waypoints[-1]
    assert math.hypot(*(frames.truth[-1, :2] - end)) < 0.3


def test_reference_storage_per_km(taught: Taught) -> None:
    summary = taught.runtime.select_references(taught.route_id, 0.35, 5.0)
    assert summary.count >= 50 / 0.35
    # the one 90 degree corner, however many references in a row it labels sharp
    assert summary.sharp_turns == 1 and summary.sharp_references > 1
    assert summary.bytes_per_km <= 12e6
    print(
        f"\nreferences: {summary.count}, {summary.bytes} B, {summary.bytes_per_km / 1e6:.2f} MB/km"
    )


@pytest.fixture(scope="module")
def repeat(taught: Taught) -> RunInfo:
    ensure_references(taught)
    taught.sim.set_occluders("pedestrians")
    try:
        reset_to_start(taught, REPEAT_CONDITION, lateral_m=0.3, heading_deg=10.0)
        info = run_to_end(taught)
    finally:
        taught.sim.set_occluders("none")
    return info


def test_repeat_from_offset_under_other_light_with_pedestrians(
    taught: Taught, repeat: RunInfo
) -> None:
    m = repeat.metrics
    print(f"\nrepeat metrics: {m}")
    assert repeat.state == "completed", repeat.stop_reason
    assert repeat.progress == 1.0
    assert m["completed"] is True
    assert m["waypoints_reached"] == m["waypoints"] >= 10
    assert m["lateral_cm"]["avg"] <= 5.0
    # the waypoints include the first 5 m, where it converges from 30 cm off (7.1 cm seen)
    assert m["lateral_cm"]["max"] <= 15.0
    # every step counts in the route-wide figure (but the first 5 m: it started off the path,
    # and the live metrics' first waypoints lie there); the target holds on it (5.0 cm seen)
    every = m["lateral_all_cm"]
    assert 0.0 < every["avg"] <= every["p95"] <= every["max"] <= 10.0
    assert every["steps"] > m["waypoints"]
    assert every["skipped_start_m"] == 5.0  # it started 30 cm off the path: still converging
    exits = m["turn_exit_cm"]  # the route's 90 degree corner
    assert exits["turns"] >= 1 and 0.0 < exits["max"] <= every["max"]
    assert m["loop_hz"] >= 10.0 * 0.95
    assert m["end_error_cm"] < 50.0


def _lateral_profile(taught: Taught, samples: Any) -> Any:
    """The recorded true poses projected onto the taught path (`server.services.ground_truth`)."""
    from server.services import ground_truth as gt

    store = taught.runtime.store
    path = gt.dedupe(store.teach_frames(taught.route_id, images=False).truth[:, :2])
    truth = np.array([[s.truth.x_m, s.truth.y_m] for s in samples if s.truth is not None])
    return gt.project(path, truth)


def test_start_offset_converges(taught: Taught, repeat: RunInfo) -> None:
    samples = taught.runtime.store.run_samples(repeat.id, images=False)
    profile = _lateral_profile(taught, samples)
    at = {d: abs(float(np.interp(d, profile.s_m, profile.lateral_m))) for d in (1.0, 5.0, 10.0)}
    print(f"\n|lateral| at 1/5/10 m: {at}")
    assert at[1.0] > 0.2  # the run really started 0.3 m off the taught path
    assert at[5.0] < 0.1
    assert at[10.0] < 0.03


def test_replay_reproduces_the_recorded_decisions(taught: Taught, repeat: RunInfo) -> None:
    report = replay_run(taught.runtime.store, repeat.id)
    print(f"\nreplay: {report.frames} frames at {report.frames_per_s:.0f} frames/s")
    assert report.frames == repeat.frames > 100
    assert report.identical, report.first
    assert report.recorded_finish == report.replayed_finish == "completed"
    # the run recorded the parameters it ran with: the sub-state estimate, the default
    loc = taught.runtime.store.run(repeat.id).params["localisation"]
    assert (loc["observe_with_pending"], loc["estimate"]) == (True, "local_mean")


def test_telemetry_streams_while_idle(taught: Taught) -> None:
    rt = taught.runtime
    with rt.telemetry.subscribe(["status", "pose", "panorama"]) as sub:
        got: dict[str, object] = {}
        deadline = time.monotonic() + 20
        while len(got) < 3 and time.monotonic() < deadline:
            got.update(sub.wait_sync(1.0))
    assert set(got) == {"status", "pose", "panorama"}
    pano = got["panorama"]
    assert isinstance(pano, np.ndarray) and pano.shape == (70, 360) and pano.dtype == np.uint8
    status = got["status"]
    assert isinstance(status, dict) and status["mode"] == "idle" and status["hardware"] == "sim"
    pose = got["pose"]
    assert isinstance(pose, dict) and pose["truth"] is not None and pose["odom"] is not None


def test_teleop_deadman_stops_the_robot_and_holder_is_exclusive(taught: Taught) -> None:
    from server.services.errors import Conflict

    rt = taught.runtime
    reset_to_start(taught, TEACHING_CONDITION)
    rt.teleop_command("alice", 0.3, 0.0)
    last_command = time.monotonic()
    with pytest.raises(Conflict, match="alice"):
        rt.teleop_command("bob", 0.3, 0.0)
    assert rt.status().teleop_holder == "alice"
    assert wait_until(lambda: taught.sim.model.moving, 10.0)
    # alice goes silent: the watchdog brakes the robot after 0.4 s (wall clock) ...
    assert wait_until(lambda: taught.sim.robot.command == (0.0, 0.0), 3.0)
    assert rt.teleop.last_trip_s is not None
    # wall clock on a loaded machine: the figures are measured in test_live_safety.py
    assert rt.params.deadman_s - 0.05 <= rt.teleop.last_trip_s - last_command < 1.0
    assert "dead-man" in (rt.status().last_stop_reason or "")
    # ... but holds teleop until 2 s of silence
    if time.monotonic() - last_command < rt.params.holder_idle_s - 0.3:
        assert rt.status().teleop_holder == "alice"
    assert wait_until(lambda: rt.status().teleop_holder is None, 3.0)
    assert_robot_stopped(taught)
    rt.teleop_command("bob", 0.0, 0.0)  # the hold has lapsed: bob may drive now
    rt.teleop_release("bob")


def test_a_run_starts_where_the_robot_is_on_the_route(taught: Taught) -> None:
    """Every run localises first (`core.global_localisation`). At the end a forward run
    would drive to (the route's end; for a reverse run its start, facing back), a run is
    refused with a hint and nothing moves; 3 m into the route (under other light), it
    starts there and completes with the usual accuracy."""
    from server.services.errors import NotAtStart

    rt = taught.runtime
    ensure_references(taught)
    truth = rt.route_truth_path(taught.route_id)
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(truth[:, :2], axis=0).T))])
    x0, y0, theta0 = truth[0]
    rt.sim_reset(float(x0), float(y0), math.degrees(theta0) + 180.0, TEACHING_CONDITION)
    with pytest.raises(NotAtStart, match="at the start") as refused:
        rt.start_run(taught.route_id, direction="reverse")
    assert "the other way" in refused.value.hint
    xe, ye, thetae = truth[-1]
    rt.sim_reset(float(xe), float(ye), math.degrees(thetae), TEACHING_CONDITION)
    with pytest.raises(NotAtStart, match="at the end of route") as refused:
        rt.start_run(taught.route_id)
    assert "Put robot at route start" in refused.value.hint
    assert rt.status().mode == "idle" and not taught.sim.model.moving
    x, y, theta = truth[int(np.searchsorted(along, 3.0))]
    rt.sim_reset(float(x), float(y), math.degrees(theta), REPEAT_CONDITION)
    taught.sim.clock.sleep(0.5)  # let the camera's auto-gain settle
    found = rt.localise(taught.route_id)
    print(f"\nlocalised 3 m in: {found.found}")
    assert found.hint is None and found.found.on_route
    assert found.found.distance_m == pytest.approx(3.0, abs=0.35)
    assert abs(found.found.heading_deg) < 3.0
    info = run_to_end(taught)
    m = info.metrics
    start_m = rt.store.run(info.id).info["start_distance_m"]
    print(f"3 m-in run: start {start_m:.2f} m, metrics {m}")
    assert start_m == pytest.approx(3.0, abs=0.35)
    assert info.state == "completed", info.stop_reason
    assert m["completed"] is True and m["waypoints"] >= 10
    assert m["lateral_cm"]["avg"] <= 5.0 and m["lateral_cm"]["max"] <= 15.0
    assert m["end_error_cm"] < 50.0


def test_a_robot_beside_the_route_is_refused_and_says_which_side(taught: Taught) -> None:
    """20 m along the route and 2 m to its left (under other light), the panorama still
    matches the place (`core.global_localisation`), but the view behind turns against the
    view ahead (`core.lateral_check`): localise says not on the route with a hint, a run
    is refused and nothing moves. 0.3 m to the left it may start."""
    from server.services.errors import NotAtStart

    rt = taught.runtime
    ensure_references(taught)
    s = taught.sim.world.routes["short"].start_pose
    c, si = math.cos(s.theta_rad), math.sin(s.theta_rad)
    for lateral_m, beside in ((0.3, False), (2.0, True)):
        x, y = s.x_m + 20.0 * c - si * lateral_m, s.y_m + 20.0 * si + c * lateral_m
        rt.sim_reset(x, y, math.degrees(s.theta_rad), REPEAT_CONDITION)
        taught.sim.clock.sleep(0.5)  # let the camera's auto-gain settle
        found = rt.localise(taught.route_id)
        print(f"\n{lateral_m:+.1f} m beside: {found.found} {found.lateral}")
        assert found.found.on_route and found.found.distance_m == pytest.approx(20.0, abs=1.5)
        assert found.lateral is not None and found.lateral.beside is beside
        assert found.on_route is not beside and (found.hint is None) is not beside
    with pytest.raises(NotAtStart, match="to the left of the taught path"):
        rt.start_run(taught.route_id)
    assert rt.status().mode == "idle" and not taught.sim.model.moving


def test_a_reverse_run_turns_round_and_drives_the_route_back_to_its_start(
    taught: Taught,
) -> None:
    """Issue 16 part 2: at the route's end, facing the way it was taught and 0.15 m to
    the side, a reverse run turns on the spot by half a turn and follows the taught path,
    sharp turn included, back to its start, as accurately as a forward run; its replay
    makes the same decisions."""
    rt = taught.runtime
    ensure_references(taught)
    truth = rt.route_truth_path(taught.route_id)
    xe, ye, thetae = truth[-4]
    rt.sim_reset(
        float(xe - math.sin(thetae) * 0.15), float(ye + math.cos(thetae) * 0.15),
        math.degrees(thetae), TEACHING_CONDITION,
    )
    taught.sim.clock.sleep(0.5)
    started = rt.start_run(taught.route_id, "zk", direction="reverse")
    assert started.direction == "reverse"
    assert abs(started.turn_deg) == pytest.approx(180.0, abs=10.0)
    assert started.start_distance_m is not None and started.start_distance_m < 1.0
    assert wait_until(lambda: "turning_deg_left" in rt.get_run(started.run_id).metrics, 5.0)
    steps: list[tuple[float, float]] = []  # the nav topic's (distance_m, taught_distance_m)
    with rt.telemetry.subscribe(["nav"]) as sub:
        deadline = time.monotonic() + 240.0
        while rt.get_run(started.run_id).state == "running" and time.monotonic() < deadline:
            nav = sub.wait_sync(1.0).get("nav")
            if nav is not None and nav["run_id"] == started.run_id:
                steps.append((nav["distance_m"], nav["taught_distance_m"]))
    info = rt.wait_run(started.run_id, timeout_s=10.0)
    if info.state == "running":
        info = rt.stop_run(started.run_id)
    record = rt.store.run(info.id).info
    # the map places the robot on the taught axis: a reverse run's distance read backwards
    length = rt.routes.load(rt.store.run(info.id).reference_set_id).length_m
    assert len(steps) > 20
    assert all(along + taught == pytest.approx(length) for along, taught in steps)
    assert steps[0][1] > steps[-1][1] + 10.0  # the taught distance falls: driving back
    m = info.metrics
    print(f"\nreverse run: turned {record['turned_deg']:.1f} deg, metrics {m}")
    assert info.state == "completed", info.stop_reason
    assert info.direction == "reverse"
    assert abs(record["turned_deg"]) == pytest.approx(180.0, abs=12.0)
    assert m["completed"] is True and m["waypoints"] >= 10
    assert m["lateral_cm"]["avg"] <= 5.0 and m["lateral_cm"]["max"] <= 15.0
    end = taught.sim.truth()
    assert math.hypot(end.x_m - truth[0][0], end.y_m - truth[0][1]) < 0.5  # at the start
    assert m["end_error_cm"] < 50.0
    report = replay_run(rt.store, info.id)
    assert report.identical, report.first
    assert report.recorded_finish == report.replayed_finish == "completed"
    # its MCAP export replays it on the reverse route too (`recorded_navigator`)
    import io

    from server.services.exchange.mcap_export import export_run
    from tests.server.services.mcap_read import read_mcap

    out = io.BytesIO()
    export_run(rt.store, info.id, out)
    assert read_mcap(out.getvalue())[2]["replay_identical"] == "true"


def test_a_run_told_where_to_stop_stops_there(taught: Taught) -> None:
    """`to_m` (a mission leg's end): from the start, a run to 10 m completes there."""
    rt = taught.runtime
    ensure_references(taught)
    reset_to_start(taught, TEACHING_CONDITION)
    run_id = rt.start_run(taught.route_id, "zk", to_m=10.0).run_id
    info = rt.wait_run(run_id, timeout_s=120.0)
    if info.state == "running":
        info = rt.stop_run(run_id)
    assert info.state == "completed", info.stop_reason
    assert_robot_stopped(taught)
    from server.services import ground_truth as gt
    from server.services import metrics

    # 10 m is a route distance (the teaching odometry): its place is the taught path's true
    # point there, as the eval's goal error takes it (wheel slip makes them differ by cm)
    frames = rt.store.teach_frames(taught.route_id, images=False)
    path = metrics.taught_path(frames.truth, metrics.route_distances_m(frames.wheels))
    assert path is not None
    goal_s = float(path.to_path_s([10.0])[0])
    end = taught.sim.truth()
    rest = gt.project(path.xy, np.array([[end.x_m, end.y_m]]), start_s_m=goal_s - 2.0)
    along = float(rest.s_m[0]) - goal_s
    print(f"\nstopped {100 * along:+.1f} cm from 10 m of route distance ({goal_s:.3f} m of path)")
    assert abs(along) <= 0.06
    # the replay re-makes every decision, the stop at the run's own end included
    report = replay_run(rt.store, run_id)
    assert report.identical, report.first
    assert report.recorded_finish == report.replayed_finish == "completed"
    # given the defaults it ran with, the replay is the same; given the paper's mode and
    # bare observation, the decisions differ
    assert replay_run(rt.store, run_id, nav_params=NavParams()).identical
    paper = replace(
        NavParams().localisation, observe_with_pending=False, estimate="mode"
    )
    assert not replay_run(
        rt.store, run_id, nav_params=replace(NavParams(), localisation=paper)
    ).identical


def test_operator_stop_and_no_teleop_while_repeating(taught: Taught) -> None:
    from server.services.errors import Conflict

    rt = taught.runtime
    ensure_references(taught)
    reset_to_start(taught, TEACHING_CONDITION)
    run_id = rt.start_run(taught.route_id).run_id
    assert rt.status().mode == "repeating" and rt.status().active_run_id == run_id
    with pytest.raises(Conflict):
        rt.teleop_command("alice", 0.3, 0.0)
    with pytest.raises(Conflict):
        rt.teach_start("another")
    assert wait_until(lambda: rt.get_run(run_id).progress > 0.01)
    info = rt.stop_run(run_id)
    assert info.state == "stopped" and info.stop_code == StopCode.OPERATOR.value
    assert_robot_stopped(taught)
    assert rt.stop_run(run_id).state == "stopped"  # idempotent


def test_integral_action_learns_a_wheel_imbalance(taught: Taught) -> None:
    """The left encoder counts 3 % more than the wheel rolls (the eval's 3 % left slip):
    the robot really curves left of what its odometry says. With the integral action (on
    by default) the steering bias learns a clockwise curvature of about that size and the run
    stays on the path."""
    rt = taught.runtime
    ensure_references(taught)
    reset_to_start(taught, TEACHING_CONDITION)
    model = taught.sim.model
    model.wheel_radius_error = (0.03, 0.0)
    assert rt.nav_params.steering.integral_m > 0
    try:
        info = run_to_end(taught)
    finally:
        model.wheel_radius_error = (0.0, 0.0)
    assert info.state == "completed", info.stop_reason
    m = info.metrics
    print(f"\nimbalance metrics: {m}")
    samples = rt.store.run_samples(info.id, images=False)
    profile = _lateral_profile(taught, samples)
    lateral_cm, s_m = 100 * np.abs(profile.lateral_m), profile.s_m
    late = s_m > s_m[-1] - 12.0  # the last 12 m: 8 m past the sharp turn (at ~29 m)
    print(
        f"|lateral| max before / over the last 12 m: {lateral_cm[~late].max():.1f} / "
        f"{lateral_cm[late].max():.1f} cm"
    )
    # A known failure of the 10 cm target: out of the sharp turn the robot is 7-11 cm off
    # (11.2 cm seen over every step, 8.1 at the waypoints): in a turn the two wheels roll
    # different distances, so a bias learnt on the straight is off by ~1.4 deg per 90 deg
    # of turn, and the parallax is blanked for 4 m after it. Elsewhere it is within ~1 cm.
    assert m["lateral_cm"]["avg"] <= 3.0 and m["lateral_cm"]["max"] <= 12.0
    every, exits = m["lateral_all_cm"], m["turn_exit_cm"]
    assert every["max"] - 0.5 <= exits["max"] <= every["max"] <= 14.0  # worst: the turn exit
    assert lateral_cm[~late].max() <= 14.0 and lateral_cm[late].max() <= 3.0
    bias = np.array([s.diagnostics.get("steer_bias_radpm", np.nan) for s in samples])
    assert np.isfinite(bias).all()
    # the left wheel rolls 1 / 1.03 of what it should: (1 - 1 / 1.03) / 0.588 m effective
    # track = 0.050 rad/m to the left, which the bias must cancel
    expected = -(1.0 - 1.0 / 1.03) / taught.sim.model.track_m
    learnt = float(np.median(bias[-50:]))
    print(f"learnt curvature bias {learnt:+.4f} rad/m (disturbance {-expected:+.4f})")
    assert learnt == pytest.approx(expected, rel=0.3)


def test_replay_command_line(taught: Taught, capsys: pytest.CaptureFixture[str]) -> None:
    """`retrace replay` on the short operator-stopped run of the previous test."""
    import json

    from server.cli import main

    rt = taught.runtime
    run = min(
        (r for r in rt.list_runs() if r.state != "running" and r.frames > 5),
        key=lambda r: r.frames,
    )
    db = str(rt.routes_db)
    assert main(["replay", str(run.id), "--db", db, "--json", "--strict"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["identical"] is True and out["frames"] == run.frames
    assert main(["replay", "99999", "--db", db]) == 2  # unknown run: a clear error


FaultFn = Callable[[Taught], None]


def _estop(t: Taught) -> None:
    t.runtime.estop("test")


def _cover(t: Taught) -> None:
    t.sim.cover_camera(True)


def _freeze(t: Taught) -> None:
    t.sim.freeze_camera(True)


def _sever(t: Taught) -> None:
    t.sim.sever_link()


def _bumper(t: Taught) -> None:
    t.sim.press_bumpers(0x02)


def _stall(t: Taught) -> None:
    t.sim.set_stall(True)


def _obstacle(t: Taught) -> None:
    p = t.sim.truth()
    t.sim.add_obstacle(p.x_m + 1.2 * math.cos(p.theta_rad), p.y_m + 1.2 * math.sin(p.theta_rad))


def _clear(t: Taught) -> None:
    t.runtime.release_estop()
    s = t.sim
    s.cover_camera(False)
    s.freeze_camera(False)
    s.restore_link()
    s.press_bumpers(0)
    s.set_stall(False)
    s.clear_obstacles()


@pytest.mark.parametrize(
    ("fault", "code"),
    [
        (_estop, StopCode.ESTOP),
        (_cover, StopCode.LOCALISATION_LOST),
        (_freeze, StopCode.CAMERA_STALE),
        (_bumper, StopCode.BUMPER),
        (_stall, StopCode.STALL),
        (_obstacle, StopCode.OBSTACLE),
        (_sever, StopCode.LINK_LOST),
    ],
    ids=["estop", "localisation", "camera", "bumper", "stall", "sonar", "link"],
)
def test_safety_stop(taught: Taught, fault: FaultFn, code: StopCode) -> None:
    rt = taught.runtime
    ensure_references(taught)
    assert wait_until(lambda: rt.status().link_ok, 15.0)  # after a previous link test
    reset_to_start(taught, TEACHING_CONDITION)
    run_id = rt.start_run(taught.route_id).run_id
    try:
        assert wait_until(lambda: rt.get_run(run_id).progress > 0.02)
        assert taught.sim.model.moving
        fault(taught)
        info = rt.wait_run(run_id, timeout_s=20.0)
        assert info.state == "stopped", info
        assert info.stop_code == code.value
        assert info.stop_reason is not None and info.stop_reason.startswith(code.value)
        assert rt.status().last_stop_reason == info.stop_reason
        assert rt.status().mode == "idle"
        # With the link gone nothing can reach the robot: its own 2 s watchdog stops it.
        assert_robot_stopped(taught, 3.0 if code is StopCode.LINK_LOST else 1.5)
        if code is StopCode.ESTOP:  # latched: no run and no teleop until released
            from server.services.errors import Conflict

            assert rt.status().estop is True
            with pytest.raises(Conflict, match="E-STOP"):
                rt.start_run(taught.route_id)
            with pytest.raises(Conflict, match="E-STOP"):
                rt.teleop_command("alice", 0.3, 0.0)
            assert_robot_stopped(taught)
    finally:
        _clear(taught)
        if rt.get_run(run_id).state == "running":
            rt.stop_run(run_id)


def test_close_waits_for_a_finishing_run_to_record_its_end(taught: Taught) -> None:
    """A run that has just ended may still be flushing its recording when the server shuts
    down (a long recorded run on a slow disk): close must wait for the run's final record
    rather than close the store under it. A second runtime on the same database, with its
    writer held for longer than close's thread joins (5 s)."""
    ensure_references(taught)
    sim = SimHardware(condition=TEACHING_CONDITION, time_scale=TIME_SCALE)
    rt = build_runtime(
        Settings(hardware="sim", routes_db=taught.runtime.routes_db),
        hardware=hardware_from_sim(sim),
    )
    rt.start()
    gate = threading.Event()
    stopper: threading.Thread | None = None
    try:
        start = sim.world.routes["short"].start_pose
        rt.sim_reset(start.x_m, start.y_m, math.degrees(start.theta_rad), TEACHING_CONDITION)
        assert wait_until(lambda: rt.status().link_ok, 15.0)
        run_id = rt.start_run(taught.route_id).run_id
        assert wait_until(lambda: rt.get_run(run_id).progress > 0.01)
        rt.writer.submit(gate.wait, 30.0)  # the disk stalls
        stopper = threading.Thread(target=rt.stop_run, args=(run_id,))
        stopper.start()
        assert wait_until(lambda: rt.get_run(run_id).state == "stopped", 10.0)
        threading.Timer(6.0, gate.set).start()
    finally:
        rt.close()
        gate.set()
        if stopper is not None:
            stopper.join(10.0)
    from server.store import RouteStore

    with RouteStore.open_in(taught.runtime.routes_db) as store:
        rec = store.run(run_id)
    assert rec.state == "stopped" and rec.stop_code == StopCode.OPERATOR.value, rec.stop_reason
    assert rec.metrics.get("completed") is False and rec.metrics.get("frames", 0) > 0


def test_shutdown_during_a_run_stops_the_robot_and_closes_the_run(taught: Taught) -> None:
    """Runs last: it closes the module's runtime."""
    rt = taught.runtime
    assert wait_until(lambda: rt.status().link_ok, 15.0)
    reset_to_start(taught, TEACHING_CONDITION)
    run_id = rt.start_run(taught.route_id).run_id
    assert wait_until(lambda: rt.get_run(run_id).progress > 0.02)
    rt.close()
    from server.store import RouteStore

    with RouteStore.open_in(rt.routes_db) as store:
        rec = store.run(run_id)
    assert rec.state == "stopped" and rec.stop_code == StopCode.SHUTDOWN.value
    assert taught.sim.robot.command == (0.0, 0.0)
    assert not taught.sim.robot.is_open
