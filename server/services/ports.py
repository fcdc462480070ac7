"""What the services drive: the `Hardware` bundle and the simulator's `SimControl` port.

The services never import the simulator or build hardware: the app (or a command) builds a
`Hardware` (`server.hardware.build_hardware`) and hands it to the `Runtime`. On the
simulator `sim` is the simulator seen through `SimControl` (ground truth, teleport, lockstep
time); on real hardware it is None.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

from core.types import Pose2D
from server.drivers.base import Camera, Robot
from server.drivers.clock import Clock


@runtime_checkable
class SimControl(Protocol):
    """The simulator as the services use it (implemented by `server.sim.hardware.SimHardware`)."""

    @property
    def condition(self) -> str:
        """The current lighting condition name."""

    @property
    def world_name(self) -> str:
        """The simulated world (recorded with the routes taught in it)."""

    @property
    def realism_name(self) -> str:
        """The simulator's realism preset (`server.sim.realism`; recorded with the routes)."""

    def truth(self) -> Pose2D:
        """The robot's true pose (world frame, m and rad)."""

    def reset(self, pose: Pose2D, condition: str | None = None) -> None:
        """Teleport the robot (at rest) to `pose`; `ValueError` outside the world."""

    def begin_lockstep(self) -> None:
        """Hand simulated time to the caller (see `server.sim.clock.SimClock`)."""

    def step_to(self, t_s: float) -> None:
        """Move simulated time and physics on to `t_s` (lockstep)."""

    def end_lockstep(self) -> None:
        """Let simulated time run freely again."""

    def open(self) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Hardware:
    """What the runtime drives: a robot, a camera, their clock, and the simulator if any.

    Attributes
    ----------
    kind:
        ``"sim"`` or ``"p3at"``.
    robot, camera:
        Opened by `Runtime.start()` (through `open()`), closed by `Runtime.close()`.
    clock:
        The clock of the robot and camera stamps (`SimClock` on the simulator).
    camera_file:
        The camera TOML file that unwarps `camera` frames.
    sim:
        The simulator (ground truth, reset, lockstep), or None on real hardware.
    """

    kind: str
    robot: Robot
    camera: Camera
    clock: Clock
    camera_file: Path
    sim: SimControl | None = None

    def open(self) -> None:
        """Open the simulator (if any: it opens its robot and camera), else robot and camera."""
        if self.sim is not None:
            self.sim.open()
        else:
            self.robot.open()
            self.camera.open()

    def close(self) -> None:
        """Stop and close everything; safe to call twice."""
        if self.sim is not None:
            self.sim.close()
            return
        for closer in (self.robot.close, self.camera.close):
            with contextlib.suppress(Exception):  # closing must always run to the end
                closer()
