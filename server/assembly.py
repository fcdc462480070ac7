"""Building the `Runtime` from the settings: where `Settings` stop.

The app and the commands read the settings once, here, and hand each part only the values
it needs: the hardware (`server.hardware.build_hardware`), the route database's directory,
the robot's limits, the navigation parameters file and the camera file reader.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from core.params import NavParams
from server.formats import read_camera_model, read_nav_params
from server.services.params import ServiceParams
from server.services.runtime import Runtime

if TYPE_CHECKING:
    from server.config import Settings
    from server.services.ports import Hardware


def build_runtime(
    settings: Settings,
    *,
    hardware: Hardware | None = None,
    params: ServiceParams | None = None,
    nav_params: NavParams | None = None,
    time_scale: float = 1.0,
) -> Runtime:
    """The runtime for `settings` (not started).

    Parameters
    ----------
    hardware:
        Prebuilt hardware (tests, `retrace eval`); default `build_hardware(settings)`.
    params:
        Services tunables; default `ServiceParams()`.
    nav_params:
        Navigation parameters; default from `settings.nav_params_file`, else the paper's.
    time_scale:
        Simulated seconds per wall second when the simulator is built here.
    """
    if nav_params is None and settings.nav_params_file is not None:
        nav_params = read_nav_params(settings.nav_params_file)
    owned = hardware is None
    if hardware is None:
        from server.hardware import build_hardware

        hardware = build_hardware(settings, time_scale=time_scale)
    try:
        return Runtime(
            settings.routes_db,
            hardware,
            max_speed_mps=settings.robot.max_speed_mps,
            max_turn_rate_dps=settings.robot.max_turn_rate_dps,
            camera_model=read_camera_model,
            params=params,
            nav_params=nav_params,
        )
    except BaseException:
        if owned:  # built here: nobody else would close its sockets
            hardware.close()
        raise
