"""A recorded drive of any robot (ROS 1 bag, ROS 2 bag, plain MCAP) as a new taught route.

Read with `rosbags`: ROS 1 ``.bag`` files and ROS 2 bag folders (``metadata.yaml`` with
sqlite3 or MCAP storage) through its `AnyReader`; a plain ``.mcap`` file (ROS 1 or ROS 2
message encodings, no ``metadata.yaml``) through the `mcap` reader with `rosbags`' type
system deserialising the messages. A ``.zip`` holding one of those is unpacked first (how a
ROS 2 bag folder travels as one upload).

Messages: images `sensor_msgs/Image` (mono8/16, rgb8, bgr8, rgba8, bgra8, 8UC1/3/4,
16UC1) or `sensor_msgs/CompressedImage` (JPEG, PNG...), either raw catadioptric frames
(unwarped with a camera model) or, with ``unwarped``, full 360° panoramas in Retrace's
column convention (DESIGN section 2: left to right = bearing −180°..180° clockwise from
ahead), resized to the panorama size; odometry `nav_msgs/Odometry`, whose planar pose
(x, y, yaw) is interpolated at each image's stamp (headers' stamps, else the bag's log time;
images outside the odometry's time span are skipped). Wheel distances are derived from the
odometry: centre travel s (signed along the heading) and left/right = s ∓ (W/2)·Δyaw with W
the orientation filter's `track_m`. Frames are kept where the robot moved or turned since
the last one (the teaching thresholds).

Everything is checked before the route exists; the route is written, then marked complete
only at the end; any failure on the way deletes it, so nothing half-imported remains.
"""

from __future__ import annotations

import contextlib
import math
import tempfile
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from core.camera import CameraModel, UnwarpMap, build_unwarp_map
from core.image import unwarp
from server.services.errors import InvalidRequest
from server.store import RouteStore, TeachFrame

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
#: sensor_msgs/Image encodings read: name -> (channels, bytes per channel).
ENCODINGS: dict[str, tuple[int, int]] = {
    "mono8": (1, 1),
    "8uc1": (1, 1),
    "mono16": (1, 2),
    "16uc1": (1, 2),
    "rgb8": (3, 1),
    "bgr8": (3, 1),
    "8uc3": (3, 1),
    "rgba8": (4, 1),
    "bgra8": (4, 1),
    "8uc4": (4, 1),
}
#: Panorama size of imported unwarped frames without a camera model (DESIGN section 1).
DEFAULT_PANORAMA = (70, 360)

_ROS1_MAGIC = b"#ROSBAG V2.0"
_MCAP_MAGIC = b"\x89MCAP"
_ZIP_MAGIC = b"PK\x03\x04"


#: The most a zipped ROS 2 bag folder may unpack to (bytes): 4 GiB.
MAX_UNZIPPED_BYTES = 4 * 1024**3

class BagError(InvalidRequest):
    """The recording cannot be made into a route (says what is wrong, and what is there)."""


@dataclass(frozen=True, slots=True)
class ImportResult:
    """What an import made: the route, its frames and length, and what was skipped."""

    route_id: int
    frames: int
    length_m: float
    images_read: int
    images_outside_odometry: int
    format: str


@dataclass(frozen=True, slots=True)
class _Message:
    topic: str
    msgtype: str
    log_ns: int
    msg: Any


def _normalise_type(name: str) -> str:
    """``pkg/Type`` (ROS 1) -> ``pkg/msg/Type`` (rosbags' names)."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _detect(path: Path) -> str:
    """``"rosbag2"`` (a folder), ``"rosbag1"``, ``"mcap"`` or ``"zip"``."""
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise BagError(f"{path} is a folder without a ROS 2 bag's metadata.yaml")
        return "rosbag2"
    with path.open("rb") as f:
        head = f.read(16)
    if head.startswith(_ROS1_MAGIC):
        return "rosbag1"
    if head.startswith(_MCAP_MAGIC):
        return "mcap"
    if head.startswith(_ZIP_MAGIC):
        return "zip"
    raise BagError(
        f"{path.name} is not a ROS 1 bag, a ROS 2 bag folder, an MCAP file or a zip of one "
        "(unrecognised file header)"
    )


class Recording(contextlib.AbstractContextManager["Recording"]):
    """An open recording: its topics and a way to read the messages of some of them."""

    def __init__(self, path: Path) -> None:
        self._stack = contextlib.ExitStack()
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"no such file or folder: {self.path}")
        kind = _detect(self.path)
        if kind == "zip":
            try:
                self.path, kind = self._unzip(self.path)
            except BaseException:
                self._stack.close()  # the unpacked folder goes at once
                raise
        self.format = kind
        self.topics: dict[str, str] = {}
        try:
            self._open()
        except BagError:
            self._stack.close()
            raise
        except Exception as error:  # rosbags / mcap errors on a damaged file
            self._stack.close()
            raise BagError(f"cannot read {path.name} as a {kind} recording: {error}") from error

    def _unzip(self, path: Path) -> tuple[Path, str]:
        folder = Path(self._stack.enter_context(tempfile.TemporaryDirectory(prefix="retrace-")))
        try:
            with zipfile.ZipFile(path) as archive:
                unpacked = sum(info.file_size for info in archive.infolist())
                if unpacked > MAX_UNZIPPED_BYTES:  # a zip bomb must not fill the disk
                    raise BagError(
                        f"{path.name} unpacks to {unpacked} bytes, over the "
                        f"{MAX_UNZIPPED_BYTES}-byte limit"
                    )
                archive.extractall(folder)
        except (zipfile.BadZipFile, OSError) as error:
            raise BagError(f"{path.name} is not a readable zip archive: {error}") from error
        metas = sorted(folder.rglob("metadata.yaml"))
        if metas:
            return metas[0].parent, "rosbag2"
        inner = sorted(p for p in folder.rglob("*") if p.suffix in (".bag", ".mcap"))
        if not inner:
            raise BagError(f"{path.name} holds no ROS 2 bag folder, .bag or .mcap file")
        return inner[0], _detect(inner[0])

    def _open(self) -> None:
        if self.format == "mcap":
            from mcap.reader import make_reader

            stream = self._stack.enter_context(self.path.open("rb"))
            self._mcap = make_reader(stream)
            summary = self._mcap.get_summary()
            if summary is None:
                raise BagError(f"{self.path.name}: the MCAP file has no summary section")
            self._schemas = summary.schemas
            for ch in summary.channels.values():
                schema = summary.schemas.get(ch.schema_id)
                self.topics[ch.topic] = _normalise_type(schema.name) if schema else "(no schema)"
            return
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        path = self.path
        if self.format == "rosbag1" and path.suffix != ".bag":  # AnyReader goes by suffix
            link = Path(self._stack.enter_context(tempfile.TemporaryDirectory())) / "drive.bag"
            link.symlink_to(path.resolve())
            path = link
        self._reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        self._stack.enter_context(self._reader)
        self.topics = {c.topic: c.msgtype for c in self._reader.connections}

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def describe(self) -> str:
        """The topics with their types, for error messages."""
        if not self.topics:
            return "the recording has no topics"
        return "topics there: " + ", ".join(f"{t} ({m})" for t, m in sorted(self.topics.items()))

    def messages(self, topic: str) -> Iterator[_Message]:
        """The messages of `topic`, deserialised, in log-time order; a damaged message is a
        `BagError` (a 422 that names the topic), never an unhandled library error."""
        try:
            yield from self._messages(topic)
        except BagError:
            raise
        except Exception as error:  # rosbags serde / mcap chunk, CRC or schema errors
            raise BagError(f"{topic}: a message cannot be read: {error}") from error

    def _messages(self, topic: str) -> Iterator[_Message]:
        msgtype = self.topics[topic]
        if self.format == "mcap":
            yield from self._mcap_messages(topic, msgtype)
            return
        conns = [c for c in self._reader.connections if c.topic == topic]
        for conn, t_ns, raw in self._reader.messages(connections=conns):
            yield _Message(
                topic, conn.msgtype, int(t_ns), self._reader.deserialize(raw, conn.msgtype)
            )

    def _mcap_messages(self, topic: str, msgtype: str) -> Iterator[_Message]:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.EMPTY)
        registered = False
        for schema, channel, message in self._mcap.iter_messages(topics=[topic]):
            if not registered:
                if schema is None or schema.encoding not in ("ros2msg", "ros1msg"):
                    raise BagError(
                        f"{topic} is not ROS-encoded (schema encoding "
                        f"{getattr(schema, 'encoding', None)!r}); ROS 1 or ROS 2 messages needed"
                    )
                store.register(get_types_from_msg(schema.data.decode(), msgtype))
                registered = True
            if channel.message_encoding == "cdr":
                msg = store.deserialize_cdr(message.data, msgtype)
            elif channel.message_encoding == "ros1":
                msg = store.deserialize_ros1(message.data, msgtype)
            else:
                raise BagError(
                    f"{topic}: message encoding {channel.message_encoding!r} is not cdr or ros1"
                )
            yield _Message(topic, msgtype, int(message.log_time), msg)


def _stamp_s(m: _Message) -> float:
    header = getattr(m.msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is not None:
        sec = int(getattr(stamp, "sec", 0))
        nsec = int(getattr(stamp, "nanosec", getattr(stamp, "nsec", 0)))
        if sec or nsec:
            return sec + nsec * 1e-9
    return m.log_ns * 1e-9


def image_to_grey(msg: Any, msgtype: str) -> NDArray[np.uint8]:
    """A `sensor_msgs/Image` or `CompressedImage` as `(H, W) uint8` grey (`BagError` for an
    encoding this does not read)."""
    if msgtype.endswith("CompressedImage"):
        data = np.asarray(msg.data, dtype=np.uint8)
        grey = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
        if grey is None:
            raise BagError(f"a CompressedImage (format {msg.format!r}) could not be decoded")
        return np.asarray(grey, dtype=np.uint8)
    encoding = str(msg.encoding).lower()
    if encoding not in ENCODINGS:
        raise BagError(
            f"image encoding {msg.encoding!r} is not supported (supported: "
            f"{', '.join(sorted(ENCODINGS))})"
        )
    channels, depth = ENCODINGS[encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < w * channels * depth or data.size < h * step:
        raise BagError(f"a {encoding} image of {w}x{h} (step {step}) has {data.size} bytes")
    rows = data[: h * step].reshape(h, step)[:, : w * channels * depth]
    if depth == 2:
        dtype = ">u2" if msg.is_bigendian else "<u2"
        wide = np.asarray(rows.copy().view(dtype), dtype=np.uint16).reshape(h, w)
        return np.asarray(wide >> 8, dtype=np.uint8)
    img = rows.reshape(h, w, channels) if channels > 1 else rows
    if channels == 1:
        return np.ascontiguousarray(img)
    rgb_order = encoding.startswith("rgb")
    code = {
        (3, True): cv2.COLOR_RGB2GRAY,
        (3, False): cv2.COLOR_BGR2GRAY,
        (4, True): cv2.COLOR_RGBA2GRAY,
        (4, False): cv2.COLOR_BGRA2GRAY,
    }[(channels, rgb_order)]
    return np.asarray(cv2.cvtColor(np.ascontiguousarray(img), code), dtype=np.uint8)


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def read_odometry(rec: Recording, topic: str) -> NDArray[np.float64]:
    """(K, 4) stamp_s, x_m, y_m, yaw_rad of every odometry message, by stamp."""
    rows = []
    for m in rec.messages(topic):
        p = m.msg.pose.pose
        rows.append((_stamp_s(m), float(p.position.x), float(p.position.y), _yaw(p.orientation)))
    odo = np.array(sorted(rows), dtype=np.float64).reshape(-1, 4)
    if odo.shape[0] >= 1:
        odo[:, 3] = np.unwrap(odo[:, 3])
    return odo


def check_topics(rec: Recording, image_topic: str, odom_topic: str) -> None:
    """`BagError` naming the topics there when a topic is missing or of the wrong type."""
    for topic, allowed, what in (
        (image_topic, IMAGE_TYPES, "image"),
        (odom_topic, (ODOMETRY_TYPE,), "odometry"),
    ):
        if topic not in rec.topics:
            raise BagError(f"no {what} topic {topic!r} in the recording; {rec.describe()}")
        if rec.topics[topic] not in allowed:
            raise BagError(
                f"{what} topic {topic!r} carries {rec.topics[topic]}, not "
                f"{' or '.join(allowed)}; {rec.describe()}"
            )


@dataclass(frozen=True, slots=True)
class ImportSettings:
    """How to read the images: `camera` unwarps raw frames; with `unwarped` they are
    panoramas already, resized to `panorama_shape` (H, W). `min_step_m` / `min_rot_rad`:
    keep a frame once the robot moved / turned this much; `min_route_m`: shortest route;
    `track_m`: wheel separation for the derived wheel distances."""

    camera: CameraModel | None
    unwarped: bool
    panorama_shape: tuple[int, int] = DEFAULT_PANORAMA
    min_step_m: float = 0.002
    min_rot_rad: float = 0.003
    min_route_m: float = 1.0
    track_m: float = 0.5

    def __post_init__(self) -> None:
        if self.unwarped == (self.camera is not None):
            raise InvalidRequest(
                "give either a camera model (raw catadioptric frames) or unwarped=True "
                "(the images are panoramas already), not both or neither"
            )


def import_recording(
    store: RouteStore,
    path: Path,
    *,
    image_topic: str,
    odom_topic: str,
    name: str,
    settings: ImportSettings,
    info: dict[str, Any] | None = None,
) -> ImportResult:
    """Make a complete route of the recording at `path` (see the module docstring).

    Raises `BagError` (an `InvalidRequest`) for a recording that cannot be imported; no
    route is left behind then.
    """
    with Recording(path) as rec:
        check_topics(rec, image_topic, odom_topic)
        odo = read_odometry(rec, odom_topic)
        if odo.shape[0] < 2:
            raise BagError(
                f"odometry topic {odom_topic!r} has {odo.shape[0]} messages; at least 2 are "
                "needed to place the images"
            )
        try:
            route_id = store.create_route(
                name,
                info={
                    "imported": True,
                    "source": Path(path).name,
                    "format": rec.format,
                    "image_topic": image_topic,
                    "odom_topic": odom_topic,
                    "unwarped": settings.unwarped,
                    **(info or {}),
                },
            )
        except ValueError as error:
            raise InvalidRequest(str(error)) from error
        try:
            result = _write_frames(store, route_id, rec, image_topic, odo, settings)
        except BaseException:
            store.delete_route(route_id)
            raise
    return result


def _write_frames(
    store: RouteStore,
    route_id: int,
    rec: Recording,
    image_topic: str,
    odo: NDArray[np.float64],
    settings: ImportSettings,
) -> ImportResult:
    """Store each image that has odometry as a teaching frame, as it is read."""
    umap: UnwarpMap | None = None
    read = outside = frames = 0
    first: NDArray[np.float64] | None = None
    last: NDArray[np.float64] | None = None
    travel = length = 0.0
    t_lo, t_hi = float(odo[0, 0]), float(odo[-1, 0])
    for m in rec.messages(image_topic):
        read += 1
        t = _stamp_s(m)
        if not t_lo <= t <= t_hi:
            outside += 1
            continue
        pose = np.array([np.interp(t, odo[:, 0], odo[:, i]) for i in (1, 2, 3)])
        if last is not None:
            step = math.hypot(*(pose[:2] - last[:2]))
            if step < settings.min_step_m and abs(pose[2] - last[2]) < settings.min_rot_rad:
                continue
            # centre travel signed along the heading: reversing counts negative
            travel += (pose[0] - last[0]) * math.cos(last[2]) + (pose[1] - last[1]) * math.sin(
                last[2]
            )
            length += step
        first = pose if first is None else first
        turn = 0.5 * settings.track_m * float(pose[2] - first[2])
        grey = image_to_grey(m.msg, m.msgtype)
        if settings.camera is not None:
            if umap is None or umap.raw_shape != grey.shape[:2]:
                umap = build_unwarp_map(settings.camera, grey.shape)
            panorama = unwarp(grey, umap)
        else:
            h, w = settings.panorama_shape
            panorama = np.asarray(
                cv2.resize(grey, (w, h), interpolation=cv2.INTER_AREA), dtype=np.uint8
            )
        store.add_teach_frame(
            route_id,
            TeachFrame(
                stamp_s=t,
                x_m=float(pose[0]),
                y_m=float(pose[1]),
                theta_rad=float(pose[2]),
                left_m=travel - turn,
                right_m=travel + turn,
                panorama=panorama,
            ),
        )
        frames += 1
        last = pose
    if frames < 2:
        raise BagError(
            f"{read} images on {image_topic!r}, {outside} outside the odometry's time span "
            f"({t_lo:.3f}..{t_hi:.3f} s): fewer than 2 frames to make a route of"
        )
    if length < settings.min_route_m:
        raise BagError(
            f"the drive is {length:.2f} m long; a route needs at least {settings.min_route_m:g} m"
        )
    record = store.finish_route(route_id)
    return ImportResult(
        route_id=route_id,
        frames=record.frames,
        length_m=record.length_m,
        images_read=read,
        images_outside_odometry=outside,
        format=rec.format,
    )
