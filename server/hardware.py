"""Building the hardware from the settings: the only place `Settings` meets the drivers.

Hardware is chosen explicitly by `settings.hardware`; nothing falls back from the real robot
to the simulator. `DRIVERS` maps a hardware kind to a factory of an *unopened* `Robot`;
`build_hardware` builds the whole `Hardware` bundle the services drive (not opened yet).
Each part gets the values it needs (a driver its URL and limits), never the settings.
Modules are imported lazily so importing this one stays cheap.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from server.drivers.clock import WallClock
from server.services.errors import HardwareUnavailable
from server.services.ports import Hardware

if TYPE_CHECKING:
    from server.config import Settings
    from server.drivers.base import Camera, Robot
    from server.sim.hardware import SimHardware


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
        If no driver has that name (the simulator is built by `build_sim`).
    """
    kind = settings.hardware
    try:
        factory = DRIVERS[kind]
    except KeyError:
        known = ", ".join(sorted(DRIVERS))
        raise ValueError(
            f"no robot driver named {kind!r} (drivers: {known}; the simulator 'sim' is "
            "built by server.hardware.build_sim)"
        ) from None
    return factory(settings)


def open_robot(settings: Settings) -> Robot:
    """Build and open the robot `settings.hardware` names. Raises `DriverInitError`."""
    robot = make_robot(settings)
    robot.open()
    return robot


def make_camera(settings: Settings) -> Camera:
    """The unopened OpenCV camera of `settings.camera` (device index, file or URL)."""
    from server.drivers.camera import OpenCvCamera

    return OpenCvCamera(settings.camera.source, max_frame_age_s=settings.camera.max_frame_age_s)


def build_sim(settings: Settings, *, time_scale: float = 1.0) -> SimHardware:
    """The simulator of `settings.sim` (world, seed, lighting, realism), unopened."""
    from server.sim.hardware import SimHardware

    sim = settings.sim
    return SimHardware(
        world_name=sim.world,
        seed=sim.seed,
        condition=sim.condition,
        time_scale=time_scale,
        realism=sim.realism,
    )


def hardware_from_sim(sim: SimHardware) -> Hardware:
    """The bundle the services drive for a built `SimHardware`."""
    return Hardware(
        kind="sim",
        robot=sim.robot,
        camera=sim.camera,
        clock=sim.clock,
        camera_file=sim.camera_file,
        sim=sim,
    )


def build_hardware(settings: Settings, *, time_scale: float = 1.0) -> Hardware:
    """Build the hardware `settings.hardware` names (not opened yet).

    ``"sim"`` builds `SimHardware` (world, robot model, ARCOS server, the real P3-AT driver
    over TCP, SimCamera) on a `SimClock(time_scale)`; ``"p3at"`` builds the P3-AT driver on
    ``settings.robot.url`` and the OpenCV camera on ``settings.camera.source``.
    `time_scale` is simulated seconds per wall second (simulator only).
    """
    if settings.hardware == "sim":
        return hardware_from_sim(build_sim(settings, time_scale=time_scale))
    if settings.hardware == "p3at":
        if settings.camera.camera_file is None:
            raise HardwareUnavailable("hardware 'p3at' needs camera.camera_file")
        return Hardware(
            kind="p3at",
            robot=make_robot(settings),
            camera=make_camera(settings),
            clock=WallClock(),
            camera_file=Path(settings.camera.camera_file),
        )
    raise HardwareUnavailable(f"unknown hardware {settings.hardware!r}")
