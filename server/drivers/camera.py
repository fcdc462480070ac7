"""Camera sources behind the `server.drivers.base.Camera` protocol.

* `OpenCvCamera`: `cv2.VideoCapture` on a device index (``"0"``), a video file or a stream
  URL. A grabber thread keeps only the newest frame; `read()` raises `CameraStale` when that
  frame is older than `max_frame_age_s` (a frozen or unplugged camera must stop the robot,
  not feed it old images). Files are paced at their own frame rate.
* `ReplayCamera`: a recorded folder of images (sorted by name) or a video file, one frame
  per `read()`; at the end it raises `ReplayFinished` (a `CameraStale`) unless `loop`.

`server.sim.camera.SimCamera` implements the same protocol.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from server.drivers.base import CameraFrame, OpenCloseContext
from server.drivers.errors import CameraStale, DriverInitError, DriverIOError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"})


class ReplayFinished(CameraStale):
    """A replay source has no more frames."""


def parse_source(source: str | int) -> str | int:
    """A VideoCapture source: an all-digit string is a device index, anything else a path/URL."""
    if isinstance(source, int):
        if source < 0:
            raise ValueError(f"camera device index must be >= 0, got {source}")
        return source
    text = source.strip()
    if not text:
        raise ValueError("camera source is empty")
    return int(text) if text.isdigit() else text


def _as_uint8(image: NDArray[Any]) -> NDArray[np.uint8]:
    """BGR or grey uint8: drops alpha, scales 16-bit down."""
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise DriverIOError(f"unsupported image dtype {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]
    elif image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    return np.ascontiguousarray(image)


class OpenCvCamera(OpenCloseContext):
    """A live camera (or a file/stream played in real time) through OpenCV.

    Parameters
    ----------
    source:
        Device index (int or digit string), video file path, or stream URL.
    max_frame_age_s:
        `read()` raises `CameraStale` when the newest frame is older than this (s).
    open_timeout_s:
        `open()` raises `DriverInitError` if no first frame arrives within this time (s).
    pace_files:
        Deliver file frames at the file's frame rate (else as fast as they decode).
    """

    def __init__(
        self,
        source: str | int,
        *,
        max_frame_age_s: float = 0.5,
        open_timeout_s: float = 5.0,
        pace_files: bool = True,
    ) -> None:
        if not max_frame_age_s > 0:
            raise ValueError(f"max_frame_age_s must be positive, got {max_frame_age_s}")
        self.source = parse_source(source)
        self.max_frame_age_s = max_frame_age_s
        self.open_timeout_s = open_timeout_s
        self.pace_files = pace_files
        self._cap: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._frame: CameraFrame | None = None
        self._error: str | None = None
        self.frames_grabbed = 0

    @property
    def is_file(self) -> bool:
        return isinstance(self.source, str) and Path(self.source).is_file()

    def open(self) -> None:
        """Open the source and wait for the first frame. Raises `DriverInitError`."""
        if self._cap is not None:
            return
        cap = cv2.VideoCapture(self.source)
        if not cap.isOpened():
            cap.release()
            raise DriverInitError(f"cannot open camera source {self.source!r}")
        self._cap = cap
        self._stop.clear()
        self._thread = threading.Thread(target=self._grab_loop, name="camera-grab", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + self.open_timeout_s
        while self._frame is None:
            if self._error is not None or time.monotonic() > deadline:
                reason = self._error or f"no frame within {self.open_timeout_s:.1f} s"
                self.close()
                raise DriverInitError(f"camera {self.source!r}: {reason}")
            time.sleep(0.005)

    def close(self) -> None:
        """Stop grabbing and release the device (idempotent)."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=2.0)
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()

    def read(self) -> CameraFrame:
        """The newest frame. Raises `CameraStale` if it is older than `max_frame_age_s`."""
        with self._lock:
            frame = self._frame
        if frame is None:
            raise CameraStale(f"camera {self.source!r} has delivered no frame")
        age = time.monotonic() - frame.stamp_s
        if age > self.max_frame_age_s:
            why = f" ({self._error})" if self._error else ""
            raise CameraStale(
                f"camera {self.source!r}: newest frame is {age:.2f} s old "
                f"(limit {self.max_frame_age_s:.2f} s){why}"
            )
        return frame

    def _grab_loop(self) -> None:
        cap = self._cap
        is_file = self.is_file
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0) if is_file else 0.0
        period = 1.0 / fps if (self.pace_files and is_file and 1.0 <= fps <= 240.0) else 0.0
        next_due = time.monotonic()
        failures = 0
        while not self._stop.is_set():
            ok, image = cap.read()
            if not ok or image is None:
                failures += 1
                if is_file:
                    self._error = "end of file"
                    return
                if failures >= 50:
                    self._error = "the device stopped delivering frames"
                    log.warning("camera %r: %s", self.source, self._error)
                time.sleep(0.02)
                continue
            failures = 0
            if period:
                next_due += period
                delay = next_due - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    return
            frame = CameraFrame(_as_uint8(image), time.monotonic(), self.frames_grabbed)
            with self._lock:
                self._frame = frame
            self.frames_grabbed += 1
            self._error = None


class ReplayCamera(OpenCloseContext):
    """Recorded frames, one per `read()`: a folder of images or a video file.

    Parameters
    ----------
    path:
        A directory of images (sorted by file name) or a video file.
    loop:
        Start again at the end instead of raising `ReplayFinished`.
    """

    def __init__(self, path: str | Path, *, loop: bool = False) -> None:
        self.path = Path(path)
        self.loop = loop
        self._files: list[Path] = []
        self._cap: Any = None
        self._index = 0
        self._sequence = 0
        self._open = False

    def __len__(self) -> int:
        """Number of frames (folders exact; videos as the container reports)."""
        if self._files:
            return len(self._files)
        if self._cap is not None:
            return int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        return 0

    def open(self) -> None:
        """Index the folder or open the video. Raises `DriverInitError`."""
        if self._open:
            return
        if self.path.is_dir():
            self._files = sorted(
                p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES
            )
            if not self._files:
                raise DriverInitError(
                    f"no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in {self.path}"
                )
        elif self.path.is_file():
            cap = cv2.VideoCapture(str(self.path))
            if not cap.isOpened():
                cap.release()
                raise DriverInitError(f"cannot open video {self.path}")
            self._cap = cap
        else:
            raise DriverInitError(f"replay source {self.path} does not exist")
        self._index = 0
        self._open = True

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self._open = False

    def read(self) -> CameraFrame:
        """The next recorded frame. Raises `ReplayFinished` at the end (unless `loop`)."""
        if not self._open:
            raise DriverIOError(f"replay {self.path} is not open")
        image = self._next_image()
        if image is None and self.loop and self._sequence > 0:
            self._rewind()
            image = self._next_image()
        if image is None:
            raise ReplayFinished(f"replay {self.path} finished after {self._index} frames")
        frame = CameraFrame(_as_uint8(image), time.monotonic(), self._sequence)
        self._sequence += 1
        return frame

    def _rewind(self) -> None:
        self._index = 0
        if self._cap is not None:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)

    def _next_image(self) -> NDArray[Any] | None:
        if self._files:
            if self._index >= len(self._files):
                return None
            path = self._files[self._index]
            image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if image is None:
                raise DriverIOError(f"cannot decode image {path}")
            self._index += 1
            return np.asarray(image)
        ok, image = self._cap.read()
        if not ok or image is None:
            return None
        self._index += 1
        return np.asarray(image)
