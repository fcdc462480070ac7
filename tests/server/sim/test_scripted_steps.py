"""Scripted stepping (`server.sim.stepping`): the loop takes exactly the steps granted, and a
scripted teaching is the same on every invocation, bit for bit."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from server.config import RealismName
from server.sim.stepping import StepGate, Stepper


def test_the_loop_takes_exactly_the_steps_granted() -> None:
    gate = StepGate()
    taken: list[int] = []
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            gate.pass_through()
            taken.append(1)
            time.sleep(0.001)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        time.sleep(0.02)
        assert taken  # free: it runs on its own
        gate.take()
        held = len(taken)
        time.sleep(0.05)
        assert len(taken) == held  # held: not a step
        gate.grant(3)
        assert len(taken) == held + 3  # back at the gate after exactly three
        clock = [0.0]
        stepper = Stepper(gate, lambda: clock[0])
        with pytest.raises(ValueError, match="steps"):
            stepper.step(0)
        assert stepper.run_until(lambda: len(taken) >= held + 5, max_s=1.0)
        assert len(taken) == held + 5 and stepper.steps == 2
        assert not stepper.run_until(lambda: False, max_s=0.0)  # no simulated time passes
        gate.release()
        time.sleep(0.02)
        assert len(taken) > held + 5  # free again
    finally:
        gate.release()
        stop.set()
        thread.join(timeout=2)
    with pytest.raises(RuntimeError, match="take"):
        gate.grant()


def test_holding_a_gate_that_no_loop_passes_is_an_error() -> None:
    with pytest.raises(RuntimeError, match="did not come to a step"):
        StepGate().take(timeout_s=0.1)


@dataclass(frozen=True)
class Teaching:
    """A scripted teaching's frames, and what the stall hook saw."""

    frames: Any
    link_ok: bool  # the robot link was up when the operator stopped driving
    stalls_s: tuple[float, ...]  # wall time of each stalled camera read (s)


def _stall_camera(sim: Any, at_read: int, stall_s: float) -> list[float]:
    """Make the `at_read`-th camera read from now on take `stall_s` more wall time (a render
    on a loaded machine); returns the list each stall's measured wall time goes to."""
    read = sim.camera.read
    reads = [0]
    stalls: list[float] = []

    def slow_read() -> Any:
        reads[0] += 1
        if reads[0] == at_read:
            t0 = time.monotonic()
            time.sleep(stall_s)
            stalls.append(time.monotonic() - t0)
        return read()

    sim.camera.read = slow_read
    return stalls


def _scripted_teaching(
    db_root: Path, realism: RealismName = "easy", *, stall_s: float = 0.0
) -> Teaching:
    """Teach 6 m of the short route's start by the scripted operator, in scripted steps;
    with `stall_s`, one camera read 3 s into the teaching takes that much wall time more."""
    from server.eval.closed_loop import StackConfig, make_runtime
    from server.eval.scripted import drive_polyline
    from server.sim.conditions import TEACHING_CONDITION
    from server.sim.hardware import SimHardware

    config = StackConfig(
        world="campus", seed=0, time_scale=50.0, db_root=db_root, realism=realism
    )
    runtime = make_runtime(config, db_root / "db", condition=TEACHING_CONDITION)
    try:
        sim = runtime.hardware.sim
        assert isinstance(sim, SimHardware)
        start = sim.world.routes["short"].start_pose
        runtime.sim_reset(start.x_m, start.y_m, np.degrees(start.theta_rad), None)
        time.sleep(0.05 + 0.1 * np.random.default_rng().random())  # a different wall moment
        ahead = np.array([np.cos(start.theta_rad), np.sin(start.theta_rad)])
        left = np.array([-ahead[1], ahead[0]])
        origin = np.array([start.x_m, start.y_m])
        points = [origin, origin + 3.0 * ahead, origin + 5.0 * ahead + 1.0 * left]
        with sim.scripted() as steps:
            route_id = runtime.teach_start("scripted")
            stalls = _stall_camera(sim, 30, stall_s) if stall_s > 0 else []
            drive_polyline(runtime, points, wait=steps.sleep)
            link_ok = sim.robot.link_ok and runtime.status().link_ok
        runtime.teach_stop()
        return Teaching(runtime.store.teach_frames(route_id), link_ok, tuple(stalls))
    finally:
        runtime.close()


@pytest.fixture(scope="module")
def unstalled(tmp_path_factory: pytest.TempPathFactory) -> Callable[[RealismName], Teaching]:
    """The scripted teaching of a realism preset, taught once per module."""
    taught: dict[str, Teaching] = {}

    def teaching(realism: RealismName) -> Teaching:
        if realism not in taught:
            taught[realism] = _scripted_teaching(tmp_path_factory.mktemp(realism), realism)
        return taught[realism]

    return teaching


def assert_same_teaching(first: Teaching, second: Teaching) -> None:
    a_frames, b_frames = first.frames, second.frames
    assert len(a_frames) == len(b_frames) > 20
    for field in ("stamps_s", "poses", "wheels", "truth", "panoramas"):
        a, b = getattr(a_frames, field), getattr(b_frames, field)
        assert np.array_equal(a, b), f"{field} differs between two invocations"
    assert a_frames.stamps_s[0] >= 1000.0  # time restarted
    assert first.link_ok and second.link_ok


@pytest.mark.slow
@pytest.mark.parametrize("realism", ["easy", "campus"])
def test_a_scripted_teaching_is_the_same_on_every_invocation(
    tmp_path: Path, realism: RealismName, unstalled: Callable[[RealismName], Teaching]
) -> None:
    assert_same_teaching(unstalled(realism), _scripted_teaching(tmp_path, realism))


@pytest.mark.slow
def test_a_step_that_stalls_seconds_of_wall_time_changes_nothing(
    tmp_path: Path, unstalled: Callable[[RealismName], Teaching]
) -> None:
    """Lockstep: the robot link is judged on the simulated clock as well as the wall's, so
    a camera read that takes 3 s (beyond the driver's 2 s link timeout) while simulated
    time stands still neither loses the link nor changes a bit of the teaching."""
    stalled = _scripted_teaching(tmp_path, "easy", stall_s=3.0)
    assert len(stalled.stalls_s) == 1 and stalled.stalls_s[0] >= 3.0
    assert_same_teaching(unstalled("easy"), stalled)
