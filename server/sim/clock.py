"""Clocks for the services loop, the simulated robot and the simulated camera.

`SimClock(time_scale)` runs simulated time `time_scale` times faster than the wall clock, so
closed-loop tests and `retrace eval` can run faster than real time; every simulated component
(ARCOS server physics, SimCamera stamps, the services loop) reads the same clock. `WallClock`
is the real-hardware clock (`time.monotonic`, in `server.drivers.clock` beside the
`Clock` protocol).

Lockstep: `SimClock.begin_lockstep()` hands simulated time to one driver (the services'
control loop), which then moves it with `advance_to(t)`; `now()` stands still in between and
`sleep()` waits for the driver to move time on. So the loop runs at exactly its nominal
simulated rate however loaded the machine is, and is never starved by its own computing
time. `end_lockstep()` resumes free running from the current simulated time.
"""

from __future__ import annotations

import threading
import time


class SimClock:
    """Simulated time: `now()` advances `time_scale` seconds per wall-clock second.

    Parameters
    ----------
    time_scale:
        Simulated seconds per wall second (> 0); 1.0 is real time. In lockstep it is the
        upper bound the driver paces itself to.
    start_s:
        Simulated time at construction (s).

    Notes
    -----
    Thread-safe. `set_time_scale` keeps `now()` continuous (no jump) when the rate changes.
    """

    def __init__(self, time_scale: float = 1.0, *, start_s: float = 0.0) -> None:
        _check_scale(time_scale)
        self._cond = threading.Condition(threading.Lock())
        self._scale = float(time_scale)
        self._origin_wall = time.monotonic()
        self._origin_sim = float(start_s)
        self._lockstep = False
        self._t = float(start_s)

    @property
    def time_scale(self) -> float:
        return self._scale

    @property
    def lockstep(self) -> bool:
        return self._lockstep

    def now(self) -> float:
        with self._cond:
            return self._now_locked()

    def _now_locked(self) -> float:
        if self._lockstep:
            return self._t
        return self._origin_sim + (time.monotonic() - self._origin_wall) * self._scale

    def sleep(self, seconds: float) -> None:
        if seconds <= 0.0:
            return
        with self._cond:
            target = self._now_locked() + seconds
            while self._lockstep and self._t < target:
                self._cond.wait(0.1)
            if self._lockstep:
                return
            remaining = target - self._now_locked()
        if remaining > 0:
            time.sleep(remaining / self._scale)

    def set_time_scale(self, time_scale: float) -> None:
        """Change the rate from now on, keeping `now()` continuous."""
        _check_scale(time_scale)
        with self._cond:
            if not self._lockstep:
                wall = time.monotonic()
                self._origin_sim += (wall - self._origin_wall) * self._scale
                self._origin_wall = wall
            self._scale = float(time_scale)

    def wall_seconds(self, sim_seconds: float) -> float:
        """Wall-clock seconds that `sim_seconds` of simulated time take (free running)."""
        return sim_seconds / self._scale

    # ------------------------------------------------------------------ lockstep
    def begin_lockstep(self) -> None:
        """Freeze time here; from now on only `advance_to` moves it."""
        with self._cond:
            if not self._lockstep:
                self._t = self._now_locked()
                self._lockstep = True

    def advance_to(self, t_s: float) -> None:
        """Lockstep: move simulated time forward to `t_s` (never backwards) and wake
        sleepers. Raises `RuntimeError` when not in lockstep."""
        with self._cond:
            if not self._lockstep:
                raise RuntimeError("advance_to needs begin_lockstep() first")
            if t_s > self._t:
                self._t = float(t_s)
                self._cond.notify_all()

    def end_lockstep(self) -> None:
        """Resume free running from the current simulated time."""
        with self._cond:
            if self._lockstep:
                self._origin_sim = self._t
                self._origin_wall = time.monotonic()
                self._lockstep = False
                self._cond.notify_all()


def _check_scale(time_scale: float) -> None:
    if not (time_scale > 0.0 and time_scale < float("inf")):
        raise ValueError(f"time_scale must be a positive finite number, got {time_scale!r}")
