"""Teaching session: records the operator's drive into the route store, frame by frame.

Every camera frame on which the robot has moved (or turned) since the last recorded frame is
stored with its odometry, stamp and (simulator) ground truth, one durable transaction per
frame, so an interrupted teaching run keeps everything up to the last frame and its route
stays marked incomplete. At 10 Hz and the paper's 0.6 m/s, frames are 6 cm apart (the issue
asks for at least every 7 cm); `TeachProgress.max_gap_m` reports the largest gap.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core.types import Pose2D
from server.drivers.base import RobotState
from server.services.models import TeachProgress
from server.services.params import ServiceParams
from server.store import RouteStore, TeachFrame


class TeachSession:
    """Recorder of one route.

    Parameters
    ----------
    store, route_id, name:
        Where to record (the route already exists, incomplete).
    started_s:
        Runtime-clock time at `teach_start`.
    params:
        Recording thresholds (`teach_min_step_m`, `teach_min_rot_rad`).
    submit:
        Runs the store write (default: inline); the runtime passes its `BackgroundWriter`.
    """

    def __init__(
        self,
        store: RouteStore,
        route_id: int,
        name: str,
        started_s: float,
        params: ServiceParams,
        submit: Callable[..., None] | None = None,
    ) -> None:
        self.store = store
        self._submit: Callable[..., None] = submit if submit is not None else _call
        self.route_id = route_id
        self.name = name
        self.started_s = started_s
        self.params = params
        self.frames = 0
        self.length_m = 0.0
        self.max_gap_m = 0.0
        self._last: RobotState | None = None
        self._last_t = started_s
        self._closed = False
        self._lock = threading.Lock()  # offer (control loop) vs close (teach_stop)

    def close(self) -> None:
        """Take no more frames: called by `teach_stop` before the route is completed, so a
        frame the control loop is offering at that instant is never written afterwards."""
        with self._lock:
            self._closed = True

    def offer(
        self,
        t_s: float,
        panorama: NDArray[np.uint8],
        state: RobotState,
        truth: Pose2D | None = None,
    ) -> bool:
        """Record this frame if the robot moved since the last one; True if recorded.

        A closed session records nothing and returns False.
        """
        with self._lock:
            if self._closed:
                return False
            return self._offer(t_s, panorama, state, truth)

    def _offer(
        self,
        t_s: float,
        panorama: NDArray[np.uint8],
        state: RobotState,
        truth: Pose2D | None,
    ) -> bool:
        self._last_t = t_s
        last = self._last
        if last is not None:
            moved = 0.5 * (abs(state.left_m - last.left_m) + abs(state.right_m - last.right_m))
            turned = abs(state.theta_rad - last.theta_rad)
            if moved < self.params.teach_min_step_m and turned < self.params.teach_min_rot_rad:
                return False
            step = math.hypot(state.x_m - last.x_m, state.y_m - last.y_m)
        else:
            step = 0.0
        self._submit(
            self.store.add_teach_frame,
            self.route_id,
            TeachFrame(
                stamp_s=t_s,
                x_m=state.x_m,
                y_m=state.y_m,
                theta_rad=state.theta_rad,
                left_m=state.left_m,
                right_m=state.right_m,
                panorama=panorama,
                truth=truth,
            ),
        )
        self.frames += 1
        self.length_m += step
        self.max_gap_m = max(self.max_gap_m, step)
        self._last = state
        return True

    def progress(self) -> TeachProgress:
        return TeachProgress(
            route_id=self.route_id,
            name=self.name,
            frames=self.frames,
            length_m=self.length_m,
            elapsed_s=self._last_t - self.started_s,
            max_gap_m=self.max_gap_m,
        )


def _call(fn: Callable[..., Any], *args: Any) -> None:
    fn(*args)
