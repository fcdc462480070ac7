"""Small recorded drives written with `rosbags` from simulator renders (for import tests).

A straight drive at constant speed: camera frames every `frame_dt_s`, odometry at 20 Hz on
other stamps (so the importer must interpolate), in an odometry frame rotated by
`ODOM_YAW` and shifted by `ODOM_SHIFT` from the world (so yaw and frames are exercised).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from core.camera import CameraModel, build_unwarp_map
from core.image import unwarp
from core.types import Pose2D

ODOM_YAW = math.radians(30.0)
ODOM_SHIFT = (1.0, 2.0)
T0_NS = 1_700_000_000 * 10**9


@dataclass(frozen=True)
class Drive:
    """What a bag holds: image stamps (s after T0), their true world poses and images."""

    image_t_s: NDArray[np.float64]
    truth: NDArray[np.float64]  # (N, 3) world x, y, theta
    images: list[NDArray[np.uint8]]  # raw donut frames or panoramas
    odom_t_s: NDArray[np.float64]
    length_m: float
    speed_mps: float

    def world_at(self, t_s: float) -> tuple[float, float, float]:
        return (self.speed_mps * t_s, 0.0, 0.0)


def to_odom(x: float, y: float, theta: float) -> tuple[float, float, float]:
    c, s = math.cos(ODOM_YAW), math.sin(ODOM_YAW)
    return (ODOM_SHIFT[0] + c * x - s * y, ODOM_SHIFT[1] + s * x + c * y, theta + ODOM_YAW)


def render_drive(
    world: object,
    camera: CameraModel,
    condition: object,
    *,
    length_m: float = 4.0,
    step_m: float = 0.1,
    panoramas: bool = False,
) -> Drive:
    """Render a straight drive along +x from the origin (frames every `step_m`)."""
    from server.sim.render import Renderer

    renderer = Renderer(world, camera, condition, seed=0)  # type: ignore[arg-type]
    speed = 0.5
    n = round(length_m / step_m) + 1
    t = np.arange(n) * step_m / speed + 0.05
    truth = np.stack([speed * t, np.zeros(n), np.zeros(n)], axis=1)
    images = []
    umap = None
    for k in range(n):
        raw = renderer.render_raw(Pose2D(float(truth[k, 0]), 0.0, 0.0), float(t[k]))
        if panoramas:
            umap = umap or build_unwarp_map(camera, raw.shape)
            images.append(unwarp(raw, umap))
        else:
            images.append(np.asarray(raw, dtype=np.uint8))
    odom_t = np.arange(0.0, t[-1] + 0.1, 0.05) + 0.013
    return Drive(t, truth, images, odom_t, length_m, speed)


def _header(store: object, t_s: float, frame: str) -> object:
    ns = T0_NS + round(t_s * 1e9)
    Header = store.types["std_msgs/msg/Header"]  # type: ignore[attr-defined]
    Time = store.types["builtin_interfaces/msg/Time"]  # type: ignore[attr-defined]
    stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
    if "seq" in Header.__dataclass_fields__:  # ROS 1
        return Header(seq=0, stamp=stamp, frame_id=frame)
    return Header(stamp=stamp, frame_id=frame)


def _messages(
    store: object, drive: Drive, *, compressed: bool, rgb: bool, encoding: str | None = None
) -> list[tuple[str, str, int, object]]:
    t = store.types  # type: ignore[attr-defined]
    out: list[tuple[str, str, int, object]] = []
    for k, ts in enumerate(drive.image_t_s):
        img = drive.images[k]
        if compressed:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
            assert ok
            msg = t["sensor_msgs/msg/CompressedImage"](
                header=_header(store, ts, "camera"), format="jpeg", data=buf.ravel()
            )
            kind = "sensor_msgs/msg/CompressedImage"
        else:
            data = np.repeat(img[:, :, None], 3, axis=2) if rgb else img
            h, w = img.shape
            msg = t["sensor_msgs/msg/Image"](
                header=_header(store, ts, "camera"),
                height=h,
                width=w,
                encoding=encoding or ("rgb8" if rgb else "mono8"),
                is_bigendian=0,
                step=w * (3 if rgb else 1),
                data=np.ascontiguousarray(data).ravel(),
            )
            kind = "sensor_msgs/msg/Image"
        out.append(("/camera/image", kind, T0_NS + round(ts * 1e9), msg))
    Pose, Point, Quat = (
        t["geometry_msgs/msg/Pose"],
        t["geometry_msgs/msg/Point"],
        t["geometry_msgs/msg/Quaternion"],
    )
    PwC, TwC = t["geometry_msgs/msg/PoseWithCovariance"], t["geometry_msgs/msg/TwistWithCovariance"]
    Twist, Vec = t["geometry_msgs/msg/Twist"], t["geometry_msgs/msg/Vector3"]
    for ts in drive.odom_t_s:
        x, y, th = to_odom(*drive.world_at(float(ts)))
        msg = t["nav_msgs/msg/Odometry"](
            header=_header(store, float(ts), "odom"),
            child_frame_id="base_link",
            pose=PwC(
                pose=Pose(
                    position=Point(x=x, y=y, z=0.0),
                    orientation=Quat(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)),
                ),
                covariance=np.zeros(36),
            ),
            twist=TwC(
                twist=Twist(
                    linear=Vec(x=drive.speed_mps, y=0.0, z=0.0), angular=Vec(x=0.0, y=0.0, z=0.0)
                ),
                covariance=np.zeros(36),
            ),
        )
        out.append(("/odom", "nav_msgs/msg/Odometry", T0_NS + round(ts * 1e9), msg))
    out.sort(key=lambda m: m[2])
    return out


def write_ros2(
    path: Path, drive: Drive, *, storage: str = "sqlite3", compressed: bool = True
) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns: dict[str, object] = {}
        for topic, kind, ns, msg in _messages(store, drive, compressed=compressed, rgb=False):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, kind, typestore=store)
            writer.write(conns[topic], ns, store.serialize_cdr(msg, kind))  # type: ignore[arg-type]
    return path


def write_ros1(
    path: Path,
    drive: Drive,
    *,
    compressed: bool = False,
    rgb: bool = True,
    encoding: str | None = None,
) -> Path:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as writer:
        conns: dict[str, object] = {}
        for topic, kind, ns, msg in _messages(
            store, drive, compressed=compressed, rgb=rgb, encoding=encoding
        ):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, kind, typestore=store)
            writer.write(conns[topic], ns, store.serialize_ros1(msg, kind))  # type: ignore[arg-type]
    return path
