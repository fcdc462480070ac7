"""Safety checks and the speed schedule: known answers and properties."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.types import Twist
from server.drivers.base import RobotState
from server.drivers.p3at.params import P3AT_SONAR
from server.services.models import StopCode
from server.services.params import ServiceParams
from server.services.safety import (
    StallMonitor,
    check_bumpers,
    check_sonar,
    schedule_speed,
    sonar_obstacle,
)

P = ServiceParams()
RING = P3AT_SONAR  # the robot's sonar_poses


def state(**kw: object) -> RobotState:
    base: dict[str, object] = dict(
        stamp_s=0.0,
        x_m=0.0,
        y_m=0.0,
        theta_rad=0.0,
        left_m=0.0,
        right_m=0.0,
        v_mps=0.5,
        omega_radps=0.0,
        battery_v=13.0,
        motors_enabled=True,
    )
    base.update(kw)
    return RobotState(**base)  # type: ignore[arg-type]


FAR = (5.0,) * 16


def test_no_echo_no_stop() -> None:
    assert check_sonar(state(sonar_m=FAR), P, RING) is None
    assert sonar_obstacle((), P, RING) is None


def test_front_echo_inside_the_box_stops() -> None:
    ranges = list(FAR)
    ranges[3] = 0.30  # 10 deg left: 0.295 ahead, 0.05 aside
    stop = check_sonar(state(sonar_m=tuple(ranges)), P, RING)
    assert stop is not None and stop.code is StopCode.OBSTACLE
    assert "sonar 3" in stop.reason and stop.reason.startswith("sonar obstacle")


def test_side_echo_beside_the_path_does_not_stop() -> None:
    ranges = list(FAR)
    ranges[0] = 0.30  # 90 deg left: a wall alongside, not in the way
    ranges[1] = 0.60  # 50 deg: 0.39 ahead but 0.46 aside
    assert sonar_obstacle(tuple(ranges), P, RING) is None


def test_rear_ring_is_ignored_and_bad_readings_are_no_echo() -> None:
    ranges = list(FAR)
    ranges[12] = 0.1
    ranges[4] = float("nan")
    ranges[5] = 0.0
    assert sonar_obstacle(tuple(ranges), P, RING) is None


def test_nearest_of_several_echoes_is_reported() -> None:
    ranges = list(FAR)
    ranges[3], ranges[4] = 0.40, 0.25
    assert sonar_obstacle(tuple(ranges), P, RING) == (4, 0.25)


def test_bumpers() -> None:
    assert check_bumpers(state()) is None
    stop = check_bumpers(state(bumpers=0b100))
    assert stop is not None and stop.code is StopCode.BUMPER and "0x0004" in stop.reason


def test_stall_reported_by_robot_stops_at_once() -> None:
    mon = StallMonitor(P)
    stop = mon.update(0.0, state(stalled=True), 0.0)
    assert stop is not None and stop.code is StopCode.STALL


def test_stall_when_commanded_but_not_moving_for_stall_s() -> None:
    mon = StallMonitor(P)
    still = state(v_mps=0.0)
    assert mon.update(0.0, still, 0.5) is None
    assert mon.update(P.stall_s - 0.01, still, 0.5) is None
    stop = mon.update(P.stall_s, still, 0.5)
    assert stop is not None and stop.code is StopCode.STALL
    # moving again resets the timer
    mon2 = StallMonitor(P)
    mon2.update(0.0, still, 0.5)
    mon2.update(1.0, state(v_mps=0.4), 0.5)
    assert mon2.update(2.0, still, 0.5) is None
    # not commanded -> never a stall
    assert StallMonitor(P).update(99.0, still, 0.0) is None


def test_schedule_known_values() -> None:
    cmd = Twist(0.6, -0.3)
    start = schedule_speed(cmd, elapsed_s=0.0, remaining_m=10, speed_limit_mps=1.0, params=P)
    assert start.v_mps == pytest.approx(0.12) and start.omega_radps == -0.3
    cruise = schedule_speed(cmd, elapsed_s=5, remaining_m=10, speed_limit_mps=1.0, params=P)
    assert cruise == cmd
    limited = schedule_speed(cmd, elapsed_s=5, remaining_m=10, speed_limit_mps=0.4, params=P)
    assert limited.v_mps == 0.4
    end = schedule_speed(cmd, elapsed_s=5, remaining_m=0.0, speed_limit_mps=1.0, params=P)
    assert end.v_mps == pytest.approx(P.end_min_mps)
    assert schedule_speed(
        Twist(0, 0), elapsed_s=5, remaining_m=5, speed_limit_mps=1, params=P
    ) == Twist(0, 0)


@given(
    v=st.floats(0, 1.2),
    w=st.floats(-2, 2),
    t=st.floats(0, 100),
    rem=st.floats(-1, 100),
    lim=st.floats(0.01, 1.5),
)
def test_schedule_never_exceeds_command_or_limit(
    v: float, w: float, t: float, rem: float, lim: float
) -> None:
    out = schedule_speed(Twist(v, w), elapsed_s=t, remaining_m=rem, speed_limit_mps=lim, params=P)
    assert 0.0 <= out.v_mps <= min(v, lim) + 1e-12
    assert out.omega_radps == w
    assert math.isfinite(out.v_mps)
