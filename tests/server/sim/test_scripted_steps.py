"""Scripted stepping (`server.sim.stepping`): the loop takes exactly the steps granted, and a
scripted teaching is the same on every invocation, bit for bit."""

from __future__ import annotations

import threading
import time
from pathlib import Path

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


def _scripted_teaching(db_root: Path, realism: RealismName = "easy") -> tuple[int, object]:
    """Teach 6 m of the short route's start by the scripted operator, in scripted steps."""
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
            drive_polyline(runtime, points, wait=steps.sleep)
        runtime.teach_stop()
        return route_id, runtime.store.teach_frames(route_id)
    finally:
        runtime.close()


@pytest.mark.slow
@pytest.mark.serial  # bit for bit only while no step outlasts the driver's 2 s wall link timeout
@pytest.mark.parametrize("realism", ["easy", "campus"])
def test_a_scripted_teaching_is_the_same_on_every_invocation(
    tmp_path: Path, realism: RealismName
) -> None:
    _, first = _scripted_teaching(tmp_path / "a", realism)
    _, second = _scripted_teaching(tmp_path / "b", realism)
    assert len(first) == len(second) > 20  # type: ignore[arg-type]
    for field in ("stamps_s", "poses", "wheels", "truth", "panoramas"):
        a, b = getattr(first, field), getattr(second, field)
        assert np.array_equal(a, b), f"{field} differs between two invocations"
    assert first.stamps_s[0] >= 1000.0  # type: ignore[attr-defined]  # time restarted
