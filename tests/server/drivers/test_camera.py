"""Camera sources: replay order and end, live-source frame-age watchdog, loud open errors."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from server.drivers.base import Camera
from server.drivers.camera import OpenCvCamera, ReplayCamera, ReplayFinished, parse_source
from server.drivers.errors import CameraStale, DriverInitError


def write_video(path: Path, n: int, fps: float = 25.0) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (64, 48))
    assert writer.isOpened()
    for i in range(n):
        writer.write(np.full((48, 64, 3), 20 + 20 * i, np.uint8))
    writer.release()


def test_parse_source() -> None:
    assert parse_source("0") == 0 and parse_source(" 2 ") == 2
    assert parse_source("rtsp://cam/stream") == "rtsp://cam/stream"
    with pytest.raises(ValueError):
        parse_source("")


def test_replay_folder_in_name_order_then_finished(tmp_path: Path) -> None:
    for i, value in enumerate([30, 90, 150]):
        cv2.imwrite(str(tmp_path / f"frame_{2 - i:03d}.png"), np.full((8, 10), value, np.uint8))
    (tmp_path / "notes.txt").write_text("not an image")
    with ReplayCamera(tmp_path) as camera:
        assert isinstance(camera, Camera) and len(camera) == 3
        frames = [camera.read() for _ in range(3)]
        with pytest.raises(ReplayFinished):
            camera.read()
    assert [int(f.image[0, 0]) for f in frames] == [150, 90, 30]  # frame_000 first
    assert [f.sequence for f in frames] == [0, 1, 2]
    assert frames[0].image.shape == (8, 10) and frames[0].image.dtype == np.uint8


def test_replay_loops_when_asked(tmp_path: Path) -> None:
    for i in range(2):
        cv2.imwrite(str(tmp_path / f"{i}.png"), np.full((4, 4, 3), 100 * i, np.uint8))
    with ReplayCamera(tmp_path, loop=True) as camera:
        values = [int(camera.read().image[0, 0, 0]) for _ in range(5)]
    assert values == [0, 100, 0, 100, 0]


def test_replay_video(tmp_path: Path) -> None:
    video = tmp_path / "run.avi"
    write_video(video, 6)
    with ReplayCamera(video) as camera:
        means = []
        while True:
            try:
                means.append(float(camera.read().image.mean()))
            except ReplayFinished:
                break
    assert len(means) == 6
    assert means == sorted(means) and means[-1] - means[0] > 80


def test_replay_missing_or_empty_source_fails_loudly(tmp_path: Path) -> None:
    with pytest.raises(DriverInitError, match="does not exist"):
        ReplayCamera(tmp_path / "nope").open()
    with pytest.raises(DriverInitError, match="no images"):
        ReplayCamera(tmp_path).open()


@pytest.mark.serial  # the video plays in real time, read against 0.15 s of frame age
def test_opencv_camera_frames_then_stale_after_the_source_ends(tmp_path: Path) -> None:
    video = tmp_path / "live.avi"
    write_video(video, 8, fps=25.0)  # 0.32 s of video, paced in real time
    with OpenCvCamera(str(video), max_frame_age_s=0.15) as camera:
        assert isinstance(camera, Camera)
        first = camera.read()
        time.sleep(0.1)
        second = camera.read()
        assert second.sequence > first.sequence  # the grabber keeps the newest frame
        deadline = time.monotonic() + 3.0
        with pytest.raises(CameraStale, match="old"):
            while time.monotonic() < deadline:
                camera.read()
                time.sleep(0.01)
    assert camera.frames_grabbed == 8


def test_opencv_camera_that_cannot_open_is_an_init_error(tmp_path: Path) -> None:
    with pytest.raises(DriverInitError, match="cannot open camera"):
        OpenCvCamera(str(tmp_path / "missing.avi"), open_timeout_s=0.5).open()
