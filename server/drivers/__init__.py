"""Hardware drivers, chosen explicitly by name: nothing falls back to the simulator.

`DRIVERS` maps a hardware kind to a factory of an *unopened* `Robot`; `open_robot(settings)`
builds and opens the one `settings.hardware` names and fails loudly (`ValueError` for an
unknown kind, `DriverInitError` if the robot does not answer). The simulator (`"sim"`) is
not a driver: `server.sim.hardware.SimHardware` runs the simulated P3-AT behind the same
`P3atRobot` driver. Modules are imported lazily so importing this package stays cheap.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from server.config import Settings
    from server.drivers.base import Camera, Robot


def _p3at(settings: Settings) -> Robot:
    from server.drivers.p3at.driver import P3atRobot

    robot = settings.robot
    return P3atRobot(
        robot.url,
        baudrate=robot.baud,
        max_speed_mps=robot.max_speed_mps,
        max_turn_rate_dps=robot.max_turn_rate_dps,
    )


DRIVERS: dict[str, Callable[[Settings], Robot]] = {"p3at": _p3at}


def make_robot(settings: Settings) -> Robot:
    """The unopened robot driver for `settings.hardware`.

    Raises
    ------
    ValueError
        If no driver has that name (the simulator is built by `server.sim.hardware`).
    """
    kind = settings.hardware
    try:
        factory = DRIVERS[kind]
    except KeyError:
        known = ", ".join(sorted(DRIVERS))
        raise ValueError(
            f"no robot driver named {kind!r} (drivers: {known}; the simulator 'sim' is "
            "built by server.sim.hardware.SimHardware)"
        ) from None
    return factory(settings)


def open_robot(settings: Settings) -> Robot:
    """Build and open the robot `settings.hardware` names. Raises `DriverInitError`."""
    robot = make_robot(settings)
    robot.open()
    return robot


def open_camera(settings: Settings) -> Camera:
    """Open the OpenCV camera of `settings.camera` (device index, file or URL)."""
    from server.drivers.camera import OpenCvCamera

    camera = OpenCvCamera(settings.camera.source, max_frame_age_s=settings.camera.max_frame_age_s)
    camera.open()
    return camera
