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


def test_a_run_with_its_own_end_stops_there_and_slows_before_it() -> None:
    """`end_m` (a mission leg's end): completed once the estimate is within 5 cm of it,
    the speed tapered over the last `end_slow_m` before it, not before the route's end."""
    route, out = _output(command=Twist(0.6, 0.0), curvature_radpm=0.0)
    distance = float(out.diagnostics.distance_m)
    slow = ServiceParams(ramp_s=0.0, end_slow_m=0.5, turn_feedforward=False)

    def at(end_m: float | None, params: ServiceParams = PLAIN) -> Any:
        return decide(
            out, t_s=10.0, started_s=0.0, route_length_m=route.length_m, speed_limit_mps=0.6,
            loc_bad_since_s=None, params=params, route=route, end_m=end_m,
        )

    assert at(distance + 0.04).finish == "completed"
    assert at(distance + 0.04).send == STOP
    going = at(distance + 0.2, slow)
    assert going.finish is None and going.send.v_mps < 0.6  # tapering before the end
    assert at(None, slow).send.v_mps == pytest.approx(0.6)  # 4 m to the route's end
    lost = decide(
        replace(out, localisation_ok=False), t_s=10.0, started_s=0.0,
        route_length_m=route.length_m, speed_limit_mps=0.6, loc_bad_since_s=None,
        params=PLAIN, route=route, end_m=distance,
    )
    assert lost.finish != "completed"  # an estimate it does not trust is no arrival
