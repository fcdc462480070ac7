"""Scripted stepping: a script (the evaluation) grants the lockstep loop its steps.

In lockstep (`server.sim.clock.SimClock`) the services' control loop moves simulated time on
by one period per tick, as fast as it computes. A script that acts beside it from another
thread (the scripted teleop operator, starting a run) lands on whichever step the thread
scheduler gives it, so the same evaluation gives different runs. While a script holds a
`StepGate`, the loop waits at the start of every step until the script grants it, and
the script acts only between steps: every action lands on the same simulated instant on every
invocation, however loaded the machine.

`Stepper` is the script's side: `step(n)`, `sleep(seconds)`, `run_until(predicate)`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

#: Wall seconds a script waits for the loop to come back to the gate before it gives up.
STEP_TIMEOUT_S = 30.0


class StepGate:
    """Where the stepping thread waits for the script's grants (thread-safe).

    Free (no script) it lets every step through. `take()` makes the next step wait;
    `grant(n)` lets n steps through and returns when the loop is back at the gate, i.e.
    when the tick after the last of them has been sensed and handled.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._held = False
        self._granted = 0
        self._at_gate = False
        self._shift_s = 0.0

    @property
    def held(self) -> bool:
        return self._held

    def pass_through(self) -> float:
        """The stepping thread, at the start of each step: wait for a grant while held.
        Returns the time the clock was moved on while it waited (s), to add to the step's
        target."""
        with self._cond:
            if not self._held:
                return 0.0
            self._at_gate = True
            self._cond.notify_all()
            while self._held and self._granted == 0:
                self._cond.wait(0.5)
            self._at_gate = False
            if self._held:
                self._granted -= 1
            shift, self._shift_s = self._shift_s, 0.0
            return shift

    def take(self, timeout_s: float = STEP_TIMEOUT_S) -> None:
        """Hold the loop at its next step; returns once it waits there (the world is still).
        `RuntimeError` if it does not get there within `timeout_s` (no loop is stepping)."""
        with self._cond:
            if self._held:
                raise RuntimeError("the simulator's steps are already scripted")
            self._held = True
            if not self._cond.wait_for(lambda: self._at_gate, timeout_s):
                self._held = False
                raise RuntimeError("the control loop did not come to a step in lockstep")

    def moved_clock(self, shift_s: float) -> None:
        """The script moved the clock on by `shift_s` while the loop waits (see
        `pass_through`)."""
        with self._cond:
            self._shift_s += shift_s

    def grant(self, steps: int = 1, timeout_s: float = STEP_TIMEOUT_S) -> None:
        """Let `steps` steps through; return when the loop waits at the gate again."""
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        with self._cond:
            if not self._held:
                raise RuntimeError("grant() needs take() first")
            self._granted += steps
            self._cond.notify_all()
            done = self._cond.wait_for(lambda: self._granted == 0 and self._at_gate, timeout_s)
            if not done:
                raise RuntimeError(f"the control loop took more than {timeout_s:g} s for a step")

    def release(self) -> None:
        """Free running again (idempotent)."""
        with self._cond:
            self._held = False
            self._granted = 0
            self._cond.notify_all()


class Stepper:
    """The script's handle on a held `StepGate` (see `SimHardware.scripted`).

    Parameters
    ----------
    gate:
        The held gate.
    now:
        The simulated clock (s).
    """

    def __init__(self, gate: StepGate, now: Callable[[], float]) -> None:
        self._gate = gate
        self._now = now
        self.steps = 0

    def step(self, steps: int = 1) -> None:
        """Let the loop take `steps` steps (each one tick, sensed and handled)."""
        self._gate.grant(steps)
        self.steps += steps

    def sleep(self, seconds: float) -> None:
        """Step until at least `seconds` of simulated time have passed (a `Clock.sleep`
        on the script's side: a scripted operator's pause between commands)."""
        target = self._now() + seconds
        while self._now() < target - 1e-9:
            self.step()

    def run_until(
        self, done: Callable[[], bool], *, max_s: float, wall_timeout_s: float | None = None
    ) -> bool:
        """Step until `done()` (checked between steps) or `max_s` of simulated time (or
        `wall_timeout_s` of wall time) have passed; whether `done()` came true."""
        end = self._now() + max_s
        wall_end = None if wall_timeout_s is None else time.monotonic() + wall_timeout_s
        while not done():
            if self._now() >= end or (wall_end is not None and time.monotonic() >= wall_end):
                return False
            self.step()
        return True
