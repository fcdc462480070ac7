"""`RobotGate`: the one door to the robot's motion: send, stop, brake and the E-STOP latch.

Every motion command of the services goes through one gate and its lock, so a stop or an
E-STOP issued from another thread can never be overtaken by a command computed just before,
and while the E-STOP is latched nothing moves the robot until an operator releases it.

Stops come in two strengths:

- `stop()`: zero velocity at the robot's normal deceleration (end of a run, a run's safety
  stop);
- `brake()`: zero velocity at the robot's maximum deceleration (the robot's `estop()`, ARCOS
  `E_STOP` on a P3-AT): the teleop dead-man and the E-STOP, so that from 0.5 m/s the robot
  is at rest well within a second.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from server.drivers.base import Robot
from server.drivers.errors import DriverError
from server.services.errors import Conflict, HardwareUnavailable

log = logging.getLogger(__name__)


class EstopLatched(Conflict):
    """A motion command was refused because the E-STOP is latched."""


@dataclass(frozen=True, slots=True)
class EstopState:
    """Whether the E-STOP is latched, why, and since when (wall-clock UNIX s)."""

    latched: bool
    reason: str | None = None
    since_unix_s: float | None = None


class RobotGate:
    """Serialises every motion command and holds the E-STOP latch.

    Parameters
    ----------
    robot:
        Returns the robot to command, or None while there is none (before start, after
        close); a gate without a robot sends nothing and never raises from a stop.
    """

    def __init__(self, robot: Callable[[], Robot | None]) -> None:
        self._robot = robot
        self.lock = threading.RLock()
        self._estop = EstopState(latched=False)
        #: `time.monotonic()` of the last brake sent (the dead-man's and E-STOP's), or None
        self.last_brake_s: float | None = None

    @property
    def estop_state(self) -> EstopState:
        return self._estop

    @property
    def latched(self) -> bool:
        return self._estop.latched

    def send(self, v_mps: float, omega_radps: float) -> None:
        """Command a velocity (m/s, rad/s).

        Raises `EstopLatched` while latched (the robot is braked again, so a latched robot
        that somehow moved stops), `HardwareUnavailable` when the robot refuses it.
        """
        with self.lock:
            if self._estop.latched:
                self.brake()
                raise EstopLatched("the E-STOP is latched: release it before driving")
            robot = self._robot()
            if robot is None:
                raise HardwareUnavailable("no robot to command")
            try:
                robot.set_velocity(v_mps, omega_radps)
            except DriverError as error:
                raise HardwareUnavailable(f"robot command failed: {error}") from error

    def stop(self) -> None:
        """Zero velocity at the normal deceleration; never raises."""
        with self.lock:
            robot = self._robot()
            if robot is None:
                return
            try:
                robot.stop()
            except Exception:
                log.warning("robot stop failed", exc_info=True)

    def brake(self) -> None:
        """Zero velocity at the robot's maximum deceleration; never raises (falls back on
        `stop()` when the robot's emergency stop fails)."""
        with self.lock:
            robot = self._robot()
            if robot is None:
                return
            self.last_brake_s = time.monotonic()
            try:
                robot.estop()
            except Exception:
                log.exception("robot emergency stop failed; sending stop")
                self.stop()

    def latch(self, reason: str) -> EstopState:
        """Latch the E-STOP and brake; returns the state (the first reason is kept while
        latched, so a second press does not overwrite why the robot stopped)."""
        with self.lock:
            if not self._estop.latched:
                self._estop = EstopState(latched=True, reason=reason, since_unix_s=time.time())
                log.warning("E-STOP latched: %s", reason)
            self.brake()
            return self._estop

    def release(self) -> EstopState:
        """Release the latch; the robot stays at rest until it is commanded again."""
        with self.lock:
            if self._estop.latched:
                log.warning("E-STOP released (was: %s)", self._estop.reason)
            self._estop = EstopState(latched=False)
            self.stop()
            return self._estop
