"""`SimCamera`: the simulator's panoramic camera behind the `Camera` protocol.

Each `read()` renders the raw donut frame at the pose and time reported by the injected
callables (normally the simulated robot's ground truth and the simulation clock), so the
navigator sees exactly where the robot really is. With `frame_period_s` the camera delivers
frames at a fixed rate: reads within one period return the same frame (same `sequence`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

from core.types import Pose2D
from server.drivers.base import CameraFrame, OpenCloseContext
from server.drivers.errors import DriverIOError
from server.sim.render import Renderer


class SimCamera(OpenCloseContext):
    """A simulated camera (implements `server.drivers.base.Camera`).

    Parameters
    ----------
    renderer : renders the frames (its auto-gain state lives across reads).
    pose_fn : returns the camera's true pose at read time.
    clock_fn : returns the simulation time (s); frames are stamped with it.
    frame_period_s : camera frame period (s); 0 renders a fresh frame on every read.
    """

    def __init__(
        self,
        renderer: Renderer,
        pose_fn: Callable[[], Pose2D],
        clock_fn: Callable[[], float],
        *,
        frame_period_s: float = 0.0,
    ) -> None:
        if frame_period_s < 0 or not math.isfinite(frame_period_s):
            raise ValueError(f"frame_period_s must be >= 0, got {frame_period_s}")
        self.renderer = renderer
        self._pose_fn = pose_fn
        self._clock_fn = clock_fn
        self._period = float(frame_period_s)
        self._lock = threading.Lock()
        self._open = False
        self._sequence = 0
        self._last: CameraFrame | None = None
        self._last_slot: int | None = None

    def open(self) -> None:
        """Start delivering frames (idempotent)."""
        with self._lock:
            self._open = True

    def close(self) -> None:
        """Stop delivering frames; safe to call twice."""
        with self._lock:
            self._open = False
            self._last = None
            self._last_slot = None

    def invalidate(self) -> None:
        """Forget the cached frame: the next read renders anew (the robot was teleported, so
        the frame of this period no longer shows where it is)."""
        with self._lock:
            self._last = None
            self._last_slot = None

    @property
    def is_open(self) -> bool:
        return self._open

    def read(self) -> CameraFrame:
        """Render (or reuse, within one frame period) the frame at the current pose and time.

        Raises
        ------
        DriverIOError
            If the camera is not open.
        """
        with self._lock:
            if not self._open:
                raise DriverIOError("simulated camera is not open")
            t = float(self._clock_fn())
            if self._period > 0:
                slot = math.floor(t / self._period)
                if self._last is not None and slot == self._last_slot:
                    return self._last
                t = slot * self._period
                self._last_slot = slot
            image = self.renderer.render_raw(self._pose_fn(), t)
            self._sequence += 1
            frame = CameraFrame(image=image, stamp_s=t, sequence=self._sequence)
            self._last = frame
            return frame

