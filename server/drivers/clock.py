"""The clock of the robot and camera stamps: a `Clock` protocol and the real `WallClock`.

Beside the `Robot` and `Camera` protocols because every driver stamps with one: real
hardware with `WallClock` (`time.monotonic`), the simulator with `server.sim.clock.SimClock`
(simulated time, possibly faster than real time, or in lockstep with the services loop).
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """A monotonic time source in seconds, with a matching sleep."""

    @property
    def time_scale(self) -> float:
        """Clock seconds per wall-clock second."""

    def now(self) -> float:
        """Seconds since an arbitrary origin; never decreases."""

    def sleep(self, seconds: float) -> None:
        """Block for `seconds` of this clock's time (no-op if <= 0)."""


class WallClock:
    """`time.monotonic()` time: the clock of real hardware."""

    @property
    def time_scale(self) -> float:
        return 1.0

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0.0:
            time.sleep(seconds)
