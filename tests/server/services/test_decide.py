"""`decide`: the navigator's output becomes the command sent, curvature terms included."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from core.end_stop import EndApproach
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
    """`end_m` (a mission leg's end): completed once the smoothed estimate is within the
    braking distance of it at the speed last sent (or the estimate itself overruns it), the
    speed tapered over the last `end_slow_m` before it, not before the route's end."""
    route, out = _output(command=Twist(0.6, 0.0), curvature_radpm=0.0)
    distance = float(out.diagnostics.distance_m)
    slow = ServiceParams(ramp_s=0.0, end_slow_m=0.5, turn_feedforward=False)
    # at 0.15 m/s: 0.015 m in the 0.1 s latency + 0.15^2 / 1.2 = 0.034 m to come to rest
    lead = 0.15 * 0.1 + 0.15**2 / (2 * 0.6)

    def at(end_m: float | None, params: ServiceParams = PLAIN, moving: float = 0.15) -> Any:
        return decide(
            out, t_s=10.0, started_s=0.0, route_length_m=route.length_m, speed_limit_mps=0.6,
            loc_bad_since_s=None, params=params, route=route, end_m=end_m, moving_mps=moving,
        )

    assert at(distance + lead - 0.002).finish == "completed"
    assert at(distance + lead - 0.002).send == STOP
    assert at(distance + lead + 0.002).finish is None  # it still has to get there
    still = at(distance + 0.03, moving=0.0)  # at rest 3 cm short: drive on
    assert still.finish is None and still.send.v_mps > 0.0
    # the smoothed estimate 30 cm short, the estimate itself 16 cm past: it overran the end
    behind = EndApproach(0.0, distance - 0.3)
    overran = decide(
        out, t_s=10.0, started_s=0.0, route_length_m=route.length_m, speed_limit_mps=0.6,
        loc_bad_since_s=None, params=PLAIN, route=route, end_m=distance - 0.16,
        approach=behind, travelled_m=0.0, moving_mps=0.15,
    )  # fmt: skip
    assert overran.approach is not None and overran.approach.smoothed_m < distance - 0.25
    assert overran.finish == "completed"
    going = at(distance + 0.2, slow)
    assert going.finish is None and going.send.v_mps < 0.6  # tapering before the end
    assert going.approach is not None and going.approach.smoothed_m == pytest.approx(distance)
    assert at(None, slow).send.v_mps == pytest.approx(0.6)  # 4 m to the route's end
    assert at(None, slow).approach is None  # nothing to track without an own end
    lost = decide(
        replace(out, localisation_ok=False), t_s=10.0, started_s=0.0,
        route_length_m=route.length_m, speed_limit_mps=0.6, loc_bad_since_s=None,
        params=PLAIN, route=route, end_m=distance,
    )
    assert lost.finish != "completed"  # an estimate it does not trust is no arrival


def test_a_step_in_the_estimate_does_not_stop_a_run_short() -> None:
    """The estimate jumps a Markov state (7 cm) ahead one frame before the end: the
    smoothed estimate, carried by the odometry, does not take the jump as arrival."""
    route, out = _output(command=Twist(0.15, 0.0), curvature_radpm=0.0)
    end = 2.0
    approach = None
    stopped_at = None
    true_m = 1.0
    for k in range(80):  # 1.5 cm a step, the estimate on the 7 cm grid of the belief
        true_m += 0.015
        jump = 0.07 if k == 58 else 0.0  # one frame's jump ahead, then back on the grid
        estimate = round(true_m / 0.07) * 0.07 + jump
        if jump:  # 11.5 cm short of the end, the estimate says 4 cm: a 5 cm rule stops
            assert estimate >= end - 0.05 and true_m < end - 0.11
        diag = replace(out.diagnostics, distance_m=estimate)
        d = decide(
            replace(out, diagnostics=diag), t_s=10.0, started_s=0.0,
            route_length_m=route.length_m, speed_limit_mps=0.15, loc_bad_since_s=None,
            params=PLAIN, route=route, end_m=end, approach=approach, travelled_m=0.015,
            moving_mps=0.15,
        )  # fmt: skip
        approach = d.approach
        if d.finish == "completed":
            stopped_at = true_m
            break
    assert stopped_at is not None
    lead = 0.15 * 0.1 + 0.15**2 / (2 * 0.6)
    # comes to rest (after `lead`) within 2.5 cm of the end; the raw rule stopped 8 cm short
    assert abs(stopped_at + lead - end) < 0.025
