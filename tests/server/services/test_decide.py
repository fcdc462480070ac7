"""`decide`: the navigator's output becomes the command sent, curvature terms included."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from core.navigator import Navigator, StepOutput
from core.params import NavParams
from core.route import Route
from core.types import STOP, OdometryIncrement, Twist
from server.services.params import ServiceParams
from server.services.run import decide

PLAIN = ServiceParams(ramp_s=0.0, end_slow_m=0.0, turn_feedforward=False)


def _output(**changes: Any) -> tuple[Route, StepOutput]:
    d = np.linspace(0.0, 4.0, 41)
    route = Route.from_panoramas(np.zeros((41, 8, 64), np.uint8), d, NavParams())
    nav = Navigator(route, NavParams())
    _, out = nav.step(
        nav.initial_state(), np.zeros((8, 64), np.uint8), OdometryIncrement(0.0, 0.0, 0.0)
    )
    return route, replace(out, at_end=False, localisation_ok=True, **changes)


def test_the_curvature_bias_goes_on_at_the_speed_sent() -> None:
    route, out = _output(command=Twist(0.6, 0.1), curvature_radpm=0.05)
    decision = decide(
        out,
        t_s=10.0,
        started_s=0.0,
        route_length_m=route.length_m,
        speed_limit_mps=0.3,
        loc_bad_since_s=None,
        params=PLAIN,
        route=route,
    )
    assert decision.finish is None
    assert decision.send == Twist(0.3, pytest.approx(0.1 + 0.3 * 0.05))


def test_a_stop_gets_no_curvature() -> None:
    route, out = _output(command=STOP, curvature_radpm=0.05)
    decision = decide(
        out,
        t_s=10.0,
        started_s=0.0,
        route_length_m=route.length_m,
        speed_limit_mps=0.6,
        loc_bad_since_s=None,
        params=PLAIN,
        route=route,
    )
    assert decision.send == STOP
