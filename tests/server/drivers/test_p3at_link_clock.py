"""The driver's link watchdog on the run's clock: `P3atRobot(clock=...)`.

A simulator in lockstep sends no status packet while its time stands still, so a step that
takes seconds of wall time must not lose the link; a silence on the simulated clock still
does. Without a clock (a real robot) the wall clock alone decides, as before.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from core.types import Pose2D
from server.drivers.errors import LinkLost
from server.drivers.p3at.driver import P3atRobot
from server.sim.arcos_server import ArcosServer
from server.sim.clock import SimClock
from server.sim.robot_model import SimRobotModel

#: The link timeout of these tests (s): five SIP cycles of 0.1 s.
TIMEOUT_S = 0.5
#: The step of simulated time (s), a SIP cycle.
STEP_S = 0.1


@dataclass
class Lockstep:
    """An ARCOS server and the driver on one `SimClock`, stepped by hand in lockstep."""

    clock: SimClock
    server: ArcosServer
    robot: P3atRobot

    def step(self, steps: int = 1) -> None:
        """Move time and the physics on by `steps` SIP cycles, as `SimHardware.step_to`
        does, and wait for the driver to have read what the server sent (or not)."""
        for _ in range(steps):
            self.server.drain(sent_bytes=self.robot.stats().bytes_tx)
            t = round(self.clock.now() + STEP_S, 6)
            self.clock.advance_to(t)
            self.server.advance_to(t)
            time.sleep(0.01)


def open_lockstep(with_clock: bool) -> Lockstep:
    clock = SimClock(1.0)
    server = ArcosServer(SimRobotModel(None, seed=0, pose=Pose2D(0, 0, 0)), clock_fn=clock.now)
    url = f"socket://127.0.0.1:{server.serve_tcp()}"
    server.start()
    robot = P3atRobot(
        url, link_timeout_s=TIMEOUT_S, close_delay_s=0.02, clock=clock if with_clock else None
    )
    robot.open()  # the handshake free running, like `SimHardware.open`
    clock.begin_lockstep()
    return Lockstep(clock, server, robot)


@pytest.fixture(params=[True, False], ids=["run-clock", "wall-clock"])
def lockstep(request: pytest.FixtureRequest) -> Iterator[Lockstep]:
    s = open_lockstep(with_clock=request.param)
    try:
        s.step(3)
        s.robot.state()  # the link is up
        yield s
    finally:
        s.robot.close()
        s.server.stop()


def wait_for_link_lost(robot: P3atRobot, timeout_s: float = 10.0) -> str:
    """The `LinkLost` message once the keep-alive thread has seen the silence."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            robot.state()
        except LinkLost as error:
            return str(error)
        time.sleep(0.02)
    raise AssertionError(f"the link was not lost within {timeout_s} s")


def test_a_long_step_in_lockstep_keeps_the_link_on_the_run_clock(lockstep: Lockstep) -> None:
    """Four link timeouts of wall time without a step: silence on the wall clock only."""
    s = lockstep
    sips = s.robot.stats().sips
    time.sleep(4 * TIMEOUT_S)
    assert s.robot.stats().sips == sips  # really silent: time stood still
    if s.robot.clock is None:  # a real robot's rule: the wall clock alone decides
        assert "no SIP" in wait_for_link_lost(s.robot)
        assert s.robot.phase == "lost" and s.robot.command == (0.0, 0.0)
        return
    assert s.robot.link_ok and s.robot.phase == "ready"
    assert s.robot.link_silence_s() <= STEP_S + 1e-9
    s.step(3)
    assert s.robot.state().stamp_s > 0 and s.robot.link_ok
    assert s.robot.stats().sips > sips


def test_a_silence_on_the_run_clock_still_loses_the_link() -> None:
    """Steps go on, the cable is pulled: lost once the silence has lasted the timeout in
    simulated time (and in wall time), not before."""
    s = open_lockstep(with_clock=True)
    try:
        s.step(3)
        s.robot.state()
        s.server.sever()
        severed_at = s.clock.now()
        time.sleep(2 * TIMEOUT_S)  # wall silence alone: not lost
        assert s.robot.link_ok
        lost_at = None
        for _ in range(100):
            s.step()
            try:
                s.robot.state()
            except LinkLost as error:
                assert "no SIP" in str(error)
                lost_at = s.clock.now()
                break
        assert lost_at is not None, "the link was never lost"
        # the last SIP came at `severed_at` at the latest and one cycle before it at the
        # earliest; the check follows every step
        assert TIMEOUT_S < lost_at - severed_at <= TIMEOUT_S + 2 * STEP_S + 1e-9
        assert s.robot.phase == "lost" and s.robot.command == (0.0, 0.0)
        with pytest.raises(LinkLost):
            s.robot.set_velocity(0.1, 0.0)
    finally:
        s.robot.close()
        s.server.stop()


def test_free_running_at_real_time_the_link_is_lost_as_before() -> None:
    """A real-time simulator (not in lockstep) with the driver on its clock: a pulled
    cable loses the link after the timeout, as on a real robot."""
    clock = SimClock(1.0)
    server = ArcosServer(SimRobotModel(None, seed=0, pose=Pose2D(0, 0, 0)), clock_fn=clock.now)
    url = f"socket://127.0.0.1:{server.serve_tcp()}"
    server.start()
    robot = P3atRobot(url, link_timeout_s=TIMEOUT_S, close_delay_s=0.02, clock=clock)
    try:
        robot.open()
        robot.set_velocity(0.2, 0.0)
        server.sever()
        assert "no SIP" in wait_for_link_lost(robot)
        assert robot.command == (0.0, 0.0)
    finally:
        robot.close()
        server.stop()
