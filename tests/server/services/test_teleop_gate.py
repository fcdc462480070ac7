"""`RobotGate` and `TeleopGate` rules, against a robot that records what it is told (the
live transport and the simulated robot are in `tests/server/api/test_live_safety.py`)."""

from __future__ import annotations

import time
from typing import Any

import pytest

from server.services.command import EstopLatched, RobotGate
from server.services.errors import Conflict, InvalidRequest
from server.services.teleop import TeleopBusy, TeleopGate, TeleopLimits


class RecordingRobot:
    """The motion half of the `Robot` protocol, recording every call."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []

    def set_velocity(self, v_mps: float, omega_radps: float) -> None:
        self.calls.append(("vel", v_mps, omega_radps))

    def stop(self) -> None:
        self.calls.append(("stop",))

    def estop(self) -> None:
        self.calls.append(("estop",))


def _gates(
    deadman_s: float = 0.05, holder_idle_s: float = 0.2, refusal: str | None = None
) -> tuple[RecordingRobot, RobotGate, TeleopGate, list[str]]:
    robot = RecordingRobot()
    gate = RobotGate(lambda: robot)  # type: ignore[arg-type, return-value]
    stops: list[str] = []
    teleop = TeleopGate(
        gate,
        TeleopLimits(v_mps=0.75, w_radps=1.2, deadman_s=deadman_s, holder_idle_s=holder_idle_s),
        refusal=lambda: refusal,
        speed_limit=lambda: 0.5,
        on_stop=stops.append,
    )
    return robot, gate, teleop, stops


def test_commands_are_clamped_to_the_limits_and_the_speed_limit() -> None:
    robot, _, teleop, _ = _gates()
    assert teleop.command("a", 9.0, -9.0) == (0.5, -1.2)
    assert robot.calls == [("vel", 0.5, -1.2)]
    with pytest.raises(InvalidRequest):
        teleop.command("a", float("nan"), 0.0)


def test_a_zero_command_brakes_and_a_refusal_refuses() -> None:
    robot, _, teleop, _ = _gates()
    teleop.command("a", 0.0, 0.0)
    assert robot.calls == [("estop",)]
    _, _, refusing, _ = _gates(refusal="a run is active")
    with pytest.raises(Conflict, match="run is active"):
        refusing.command("a", 0.2, 0.0)


def test_one_holder_until_it_is_silent_for_the_idle_time() -> None:
    _, _, teleop, _ = _gates(holder_idle_s=0.5)
    told: list[dict[str, Any]] = []
    teleop.subscribe("a", told.append)
    teleop.command("a", 0.2, 0.0)
    with pytest.raises(TeleopBusy) as busy:
        teleop.command("b", 0.2, 0.0)
    assert busy.value.holder == "a" and teleop.holder == "a"
    time.sleep(0.6)
    assert teleop.holder is None  # lapsed, even before anyone checks
    teleop.command("b", 0.2, 0.0)
    assert teleop.holder == "b"
    assert told and told[-1]["type"] == "revoked" and told[-1]["holder"] == "b"


def test_the_deadman_brakes_a_silent_moving_holder_once_and_says_why() -> None:
    robot, _, teleop, stops = _gates()
    teleop.command("a", 0.2, 0.0)
    now = time.monotonic()
    assert not teleop.check_deadman(now)  # within 50 ms: nothing
    assert teleop.check_deadman(now + 0.06)
    assert not teleop.check_deadman(now + 0.07)  # braked once, not at every check
    assert robot.calls[-1] == ("estop",) and len(stops) == 1 and "dead-man" in stops[0]
    assert teleop.holder == "a"  # the role lapses only after holder_idle_s


def test_takeover_brakes_and_tells_the_previous_holder() -> None:
    robot, _, teleop, _ = _gates(holder_idle_s=60.0)
    told: list[dict[str, Any]] = []
    teleop.subscribe("a", told.append)
    teleop.command("a", 0.2, 0.0)
    assert teleop.takeover("b") == "a"
    assert teleop.holder == "b" and robot.calls[-1] == ("estop",)
    assert told == [{"type": "revoked", "holder": "b", "reason": "taken over by b"}]


def test_a_latched_estop_refuses_motion_brakes_and_lets_nobody_take_the_role() -> None:
    robot, gate, teleop, _ = _gates(holder_idle_s=60.0)
    everyone: list[dict[str, Any]] = []
    unsubscribe = teleop.subscribe("x", everyone.append)
    teleop.command("a", 0.2, 0.0)
    gate.latch("e-stop: test")
    teleop.drop("e-stop: test")
    teleop.broadcast({"type": "estop"})
    with pytest.raises(EstopLatched):
        teleop.command("b", 0.3, 0.0)
    assert teleop.holder is None and robot.calls[-1] == ("estop",)
    assert teleop.command("b", 0.0, 0.0) == (0.0, 0.0)  # a zero is fine: it brakes
    with pytest.raises(EstopLatched):
        gate.send(0.1, 0.0)
    assert gate.latch("second press").reason == "e-stop: test"  # the first reason stays
    assert everyone == [{"type": "estop"}]
    unsubscribe()
    gate.release()
    assert not gate.latched and robot.calls[-1] == ("stop",)
    assert teleop.command("b", 0.3, 0.0) == (0.3, 0.0)


def test_a_gate_without_a_robot_never_raises_from_a_stop() -> None:
    gate = RobotGate(lambda: None)
    gate.stop()
    gate.brake()
    assert gate.latch("x").latched


class FailingRobot(RecordingRobot):
    """Refuses velocity commands after the first (a transient serial error)."""

    def set_velocity(self, v_mps: float, omega_radps: float) -> None:
        if any(call[0] == "vel" for call in self.calls):
            from server.drivers.errors import DriverIOError

            raise DriverIOError("write failed")
        super().set_velocity(v_mps, omega_radps)


def test_a_failed_send_keeps_the_deadman_armed() -> None:
    """The robot may still be moving on its previous command: silence must still brake."""
    from server.services.errors import HardwareUnavailable

    robot = FailingRobot()
    gate = RobotGate(lambda: robot)  # type: ignore[arg-type, return-value]
    teleop = TeleopGate(gate, TeleopLimits(0.75, 1.2, deadman_s=0.05, holder_idle_s=60.0))
    teleop.command("a", 0.4, 0.0)
    with pytest.raises(HardwareUnavailable):
        teleop.command("a", 0.4, 0.0)
    assert teleop.check_deadman(time.monotonic() + 0.1)
    assert robot.calls[-1] == ("estop",)


def test_takeover_is_refused_while_latched_or_during_a_run() -> None:
    _, gate, teleop, _ = _gates()
    gate.latch("e-stop: test")
    with pytest.raises(EstopLatched):
        teleop.takeover("b")
    assert teleop.holder is None
    _, _, running, _ = _gates(refusal="an autonomous run is active")
    with pytest.raises(Conflict, match="autonomous run"):
        running.takeover("b")


def test_a_provisional_estop_reason_gives_way_to_the_operators() -> None:
    _, gate, _, _ = _gates()
    gate.latch("e-stop: operator", provisional=True)
    assert gate.latch("e-stop: person on the path").reason == "e-stop: person on the path"
    assert gate.latch("e-stop: later press").reason == "e-stop: person on the path"


def test_with_a_runtime_clock_a_silence_counts_once_it_lasts_on_both_clocks() -> None:
    """A scripted operator's simulated time stands still while the machine is busy: wall
    silence alone trips nothing; silence on both clocks brakes as before."""
    robot = RecordingRobot()
    gate = RobotGate(lambda: robot)  # type: ignore[arg-type, return-value]
    sim_now = [100.0]
    teleop = TeleopGate(
        gate,
        TeleopLimits(v_mps=0.75, w_radps=1.2, deadman_s=0.05, holder_idle_s=0.2),
        clock=lambda: sim_now[0],
    )
    teleop.command("a", 0.2, 0.0)
    now = time.monotonic()
    assert not teleop.check_deadman(now + 1.0)  # a busy machine: the sim clock stood still
    assert teleop.holder == "a"
    sim_now[0] += 0.06
    assert teleop.check_deadman(now + 1.0)  # silent on both: braked
    assert robot.calls[-1] == ("estop",)
    sim_now[0] += 0.5
    assert not teleop.check_deadman(now + 0.03)  # the wall says 30 ms only: the role stays
    assert teleop.holder == "a"
