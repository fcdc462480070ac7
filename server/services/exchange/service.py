"""`DataExchange`: trajectories, MCAP exports and bag imports as the console offers them.

A thin part over the store (the `Runtime` builds one; commands use the module functions
directly): it supplies the runtime's parameters and camera model to the functions of
`trajectory`, `mcap_export` and `bag_import`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from core.camera import CameraModel
from core.params import NavParams
from server.services.exchange import bag_import, mcap_export
from server.services.exchange.trajectory import RunTrajectory, run_trajectory
from server.services.params import ServiceParams
from server.store import RouteStore


def import_settings(
    params: ServiceParams,
    nav_params: NavParams,
    *,
    camera: CameraModel | None,
    unwarped: bool,
    panorama_shape: tuple[int, int] = bag_import.DEFAULT_PANORAMA,
) -> bag_import.ImportSettings:
    """The import's frame thresholds, shortest route and track from the runtime's
    parameters (the same as live teaching)."""
    return bag_import.ImportSettings(
        camera=camera,
        unwarped=unwarped,
        panorama_shape=panorama_shape,
        min_step_m=params.teach_min_step_m,
        min_rot_rad=params.teach_min_rot_rad,
        min_route_m=params.min_route_m,
        track_m=nav_params.orientation.track_m,
    )


class DataExchange:
    """Data in and out of the store for the console (see the module docstring).

    Parameters
    ----------
    camera_model:
        The camera model in use: unwarps imported raw frames and sets the panorama size of
        imported panoramas (so they match what the robot's camera gives a run).
    """

    def __init__(
        self,
        store: RouteStore,
        params: ServiceParams,
        nav_params: NavParams,
        camera_model: Callable[[], CameraModel],
    ) -> None:
        self.store = store
        self.params = params
        self.nav_params = nav_params
        self._camera_model = camera_model

    def trajectory(self, run_id: int) -> RunTrajectory:
        return run_trajectory(self.store, run_id)

    def export_run(self, run_id: int, out: BinaryIO) -> dict[str, int]:
        return mcap_export.export_run(self.store, run_id, out)

    def export_route(self, route_id: int, out: BinaryIO) -> dict[str, int]:
        return mcap_export.export_route(self.store, route_id, out)

    def import_recording(
        self,
        path: Path,
        *,
        image_topic: str,
        odom_topic: str,
        name: str,
        unwarped: bool = False,
        source: str | None = None,
    ) -> bag_import.ImportResult:
        """Import a recording (raw frames unwarped with the camera model in use)."""
        camera = self._camera_model()
        settings = import_settings(
            self.params,
            self.nav_params,
            camera=None if unwarped else camera,
            unwarped=unwarped,
            panorama_shape=(camera.height_px, camera.width_px),
        )
        return bag_import.import_recording(
            self.store,
            path,
            image_topic=image_topic,
            odom_topic=odom_topic,
            name=name,
            settings=settings,
            info=None if source is None else {"source": source},
        )
