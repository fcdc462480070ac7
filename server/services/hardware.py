"""The hardware bundle the runtime drives, chosen explicitly by `settings.hardware`.

Nothing falls back from the real robot to the simulator: `build_hardware` builds exactly what
`settings.hardware` names and raises `HardwareUnavailable` if it cannot.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from server.drivers.base import Camera, Robot
from server.services.errors import HardwareUnavailable
from server.sim.clock import Clock, WallClock

if TYPE_CHECKING:
    from server.config import Settings
    from server.sim.hardware import SimHardware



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
        The simulator bundle (ground truth, reset), or None on real hardware.
    """

    kind: str
    robot: Robot
    camera: Camera
    clock: Clock
    camera_file: Path
    sim: SimHardware | None = None

    @classmethod
    def from_sim(cls, sim: SimHardware) -> Hardware:
        """The bundle for a built `SimHardware`."""
        return cls(
            kind="sim",
            robot=sim.robot,
            camera=sim.camera,
            clock=sim.clock,
            camera_file=sim.camera_file,
            sim=sim,
        )

    def open(self) -> None:
        """Open the simulator (if any), then the robot and camera."""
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


def build_hardware(settings: Settings, *, time_scale: float = 1.0) -> Hardware:
    """Build the hardware `settings.hardware` names (not opened yet).

    Parameters
    ----------
    settings:
        ``hardware = "sim"`` builds `SimHardware` (world, robot model, ARCOS server, the real
        P3-AT driver over TCP, SimCamera) on a `SimClock(time_scale)`; ``"p3at"`` builds the
        P3-AT driver on ``settings.robot.url`` and the OpenCV camera on
        ``settings.camera.source``.
    time_scale:
        Simulated seconds per wall second (simulator only).
    """
    if settings.hardware == "sim":
        from server.sim.hardware import SimHardware

        return Hardware.from_sim(SimHardware.from_settings(settings, time_scale=time_scale))
    if settings.hardware == "p3at":
        if settings.camera.camera_file is None:
            raise HardwareUnavailable("hardware 'p3at' needs camera.camera_file")
        from server.drivers import make_robot
        from server.drivers.camera import OpenCvCamera

        robot = make_robot(settings)
        camera = OpenCvCamera(
            settings.camera.source, max_frame_age_s=settings.camera.max_frame_age_s
        )
        return Hardware(
            kind="p3at",
            robot=robot,
            camera=camera,
            clock=WallClock(),
            camera_file=Path(settings.camera.camera_file),
        )
    raise HardwareUnavailable(f"unknown hardware {settings.hardware!r}")
