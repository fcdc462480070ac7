"""Simulator fault injection, seen through the real P3-AT driver over TCP."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest

from core.types import Pose2D
from server.drivers.p3at.driver import P3atRobot
from server.sim.clock import SimClock
from server.sim.hardware import FaultyArcosServer, Obstacle, ray_circle_distance
from server.sim.robot_model import SimRobotModel


def test_ray_circle_distance_known_answers() -> None:
    ob = Obstacle(2.0, 0.0, 0.5)
    assert ray_circle_distance(0, 0, 0.0, ob, 5.0) == pytest.approx(1.5)
    assert ray_circle_distance(0, 0, math.pi, ob, 5.0) == 5.0  # behind
    assert ray_circle_distance(0, 0, math.pi / 2, ob, 5.0) == 5.0  # beside
    assert ray_circle_distance(2.0, 0.1, 0.0, ob, 5.0) == 0.0  # inside
    assert ray_circle_distance(0, 0, 0.0, Obstacle(9.0, 0.0, 0.5), 5.0) == 5.0  # too far
    # grazing ray: perpendicular distance 0.3 < 0.5
    d = ray_circle_distance(0, 0.3, 0.0, ob, 5.0)
    assert d == pytest.approx(2.0 - math.sqrt(0.25 - 0.09))


@pytest.fixture
def robot() -> Iterator[tuple[P3atRobot, FaultyArcosServer]]:
    clock = SimClock(2.0)
    model = SimRobotModel(None, seed=0, pose=Pose2D(0, 0, 0))
    server = FaultyArcosServer(model, clock_fn=clock.now, time_scale=2.0)
    port = server.serve_tcp()
    server.start()
    bot = P3atRobot(f"socket://127.0.0.1:{port}", close_delay_s=0.02)
    bot.open()
    try:
        yield bot, server
    finally:
        bot.close()
        server.stop()


def wait_for(predicate, timeout_s: float = 3.0) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_injected_stall_and_bumpers_reach_the_driver(
    robot: tuple[P3atRobot, FaultyArcosServer],
) -> None:
    bot, server = robot
    assert wait_for(lambda: bot.state().bumpers == 0 and not bot.state().stalled)
    server.injected_stall_bumpers = 0x0101
    assert wait_for(lambda: bot.state().stalled)
    server.injected_stall_bumpers = 0x0101 | (0x05 << 1)
    assert wait_for(lambda: bot.state().bumpers == 0x05)
    server.injected_stall_bumpers = 0
    assert wait_for(lambda: not bot.state().stalled and bot.state().bumpers == 0)
