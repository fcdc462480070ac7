"""The driver's limits: the lowest of the caller's, the subclass's and the robot's own."""

from __future__ import annotations

import math
from dataclasses import astuple

import pytest

from server.drivers.p3at.config_packet import ConfigPacket
from server.drivers.p3at.limits import MotionLimits, motion_limits
from server.drivers.p3at.params import params_for_subclass

P3AT = params_for_subclass("p3at")
ROBOT = ConfigPacket(
    rot_vel_top=300,
    trans_vel_top=1200,
    rot_acc_top=400,
    trans_acc_top=2000,
    rot_vel_max=120,
    trans_vel_max=700,
    rot_accel=110,
    rot_decel=130,
    trans_accel=250,
    trans_decel=550,
)


def limits(config: ConfigPacket | None, **kwargs: float) -> MotionLimits:
    kwargs.setdefault("max_speed_mps", 2.0)
    kwargs.setdefault("max_turn_rate_radps", math.radians(400))
    return motion_limits(P3AT, config, **kwargs)


def test_the_robots_own_maxima_and_accelerations_cap_a_generous_caller() -> None:
    got = limits(ROBOT, accel_mps2=5.0, turn_accel_radps2=math.radians(500))
    assert astuple(got) == pytest.approx(
        (0.7, math.radians(120), 0.25, 0.55, math.radians(110), math.radians(130))
    )


def test_a_stricter_caller_wins() -> None:
    got = limits(ROBOT, max_speed_mps=0.3, max_turn_rate_radps=0.5, accel_mps2=0.1)
    assert (got.max_speed_mps, got.max_turn_rate_radps, got.accel_mps2) == (0.3, 0.5, 0.1)
    assert got.decel_mps2 == pytest.approx(0.55)  # never lowered by the caller


def test_without_a_config_packet_the_subclass_absolutes_apply() -> None:
    assert limits(None) == MotionLimits(1.2, math.radians(300))
    assert limits(None, accel_mps2=0.4).accel_mps2 == 0.4


def test_a_reported_zero_or_a_missing_field_caps_nothing() -> None:
    zero = ConfigPacket(trans_vel_max=0, rot_vel_max=0, trans_vel_top=900)
    got = limits(zero)
    assert got.max_speed_mps == pytest.approx(0.9)  # the top still caps
    assert got.max_turn_rate_radps == pytest.approx(math.radians(300))  # subclass absolute
    assert got.accel_mps2 is None and got.turn_decel_radps2 is None
