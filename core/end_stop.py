"""Where a run with its own end stops: a smoothed estimate, and the braking distance.

A run that ends part-way along its route (a mission leg's end at a junction, issue 16)
stops on the navigator's along-route estimate. That estimate moves in steps: the Markov
belief's mode sits on a 7 cm grid (`LocalisationParams.state_spacing_m`) and jumps a state
ahead or back as the ICC scores change, so it is off by up to ~10 cm from one frame to the
next (measured on the campus missions: sd 3.6 cm over a leg's last 3 m, jumps of 7-11 cm
in one frame). Stopping the moment it first comes within a fixed distance of the end stopped
the robot 3-12 cm short, and the next leg then set off that far beside its route.

Here the estimate's offset from the wheel odometry, which is smooth and accurate over a
metre, is averaged over the last `smoothing_m` of travel (an exponential average in
distance travelled): the smoothed estimate is the odometric distance plus that offset
(sd 0.5-0.8 cm over the same stretches). A steady odometry scale error s makes the offset
drift by s per metre, which the average trails by ~s x `smoothing_m` (2.5 cm at 5 % slip).
The run stops when it comes within the distance
the robot needs to come to rest (`braking_m`: one decision's latency at the speed sent plus
v^2 / (2 decel)), so it comes to rest at the end rather than short of it; an estimate
that runs more than `overrun_m` past the end stops it anyway. Ours, not the paper's (its
routes were followed to their ends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class EndApproach:
    """The smoothed estimate of a run so far.

    Attributes
    ----------
    odometric_m : distance travelled by the wheel odometry since the run began (m, signed).
    offset_m : the navigator's estimate minus `odometric_m`, averaged over the last
        `smoothing_m` of travel (m).
    """

    odometric_m: float
    offset_m: float

    @property
    def smoothed_m(self) -> float:
        """The smoothed along-route estimate (m)."""
        return self.odometric_m + self.offset_m


def approach(
    previous: EndApproach | None, estimate_m: float, travelled_m: float, smoothing_m: float
) -> EndApproach:
    """`previous` after a step that travelled `travelled_m` (m, odometry) and ended with
    the navigator's estimate at `estimate_m` (m along the route); the first step starts the
    average at its own offset. Standing still leaves the offset as it was."""
    if not (math.isfinite(estimate_m) and math.isfinite(travelled_m)):
        raise ValueError(f"estimate and travel must be finite, got {estimate_m}, {travelled_m}")
    if smoothing_m <= 0.0:
        raise ValueError(f"smoothing_m must be > 0, got {smoothing_m}")
    if previous is None:
        return EndApproach(travelled_m, estimate_m - travelled_m)
    odometric = previous.odometric_m + travelled_m
    weight = 1.0 - math.exp(-abs(travelled_m) / smoothing_m)
    offset = previous.offset_m + weight * (estimate_m - odometric - previous.offset_m)
    return EndApproach(odometric, offset)


def braking_m(v_mps: float, decel_mps2: float, latency_s: float) -> float:
    """How far (m) a robot at `v_mps` goes on after a stop is decided: `latency_s` at that
    speed until the stop reaches the motors, then braking at `decel_mps2`."""
    if not (math.isfinite(v_mps) and decel_mps2 > 0.0 and latency_s >= 0.0):
        raise ValueError(
            f"need a finite speed, decel > 0 and latency >= 0, got {v_mps}, {decel_mps2}, "
            f"{latency_s}"
        )
    v = max(v_mps, 0.0)
    return v * latency_s + v * v / (2.0 * decel_mps2)


def end_reached(
    state: EndApproach,
    estimate_m: float,
    end_m: float,
    *,
    v_mps: float,
    decel_mps2: float,
    latency_s: float,
    overrun_m: float,
) -> bool:
    """Stop now to come to rest at `end_m` (m along the route): the smoothed estimate is
    within the braking distance of it, or the navigator's own estimate is `overrun_m` past
    it."""
    lead = braking_m(v_mps, decel_mps2, latency_s)
    return state.smoothed_m >= end_m - lead or estimate_m >= end_m + overrun_m
