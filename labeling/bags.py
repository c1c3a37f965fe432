"""Captures from ROS bags: images at a fixed rate, each with the robot's pose at that moment.

ROS 1 `.bag` files and ROS 2 bags (a folder with `metadata.yaml`, or one of its `.db3`/`.mcap`
files) are read with the pure-Python `rosbags` package. Images are taken at `fps` frames per
second of bag time, as in the paper (1 fps); `sensor_msgs/Image` frames are encoded as PNG
(lossless), `sensor_msgs/CompressedImage` frames are passed through when they are JPEG or PNG.
The pose comes from an odometry/localisation topic, interpolated to each image's time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from labeling.errors import LabelError

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
# Preferred first: a localisation estimate (map frame) beats raw odometry.
POSE_TYPES = (
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/PoseStamped",
    "nav_msgs/msg/Odometry",
)
# A pose further than this from the image in time is not the pose of that image.
MAX_POSE_GAP_S = 1.0
ROS1_MAGIC = b"#ROSBAG V2.0"


@dataclass(frozen=True)
class BagFrame:
    """One image taken from a bag."""

    image_bytes: bytes             # JPEG or PNG file bytes
    captured_at: str               # ISO 8601, UTC
    pose: tuple[float, float, float] | None  # (x, y, yaw) in metres / radians, or None
    topic: str
    timestamp_ns: int              # bag time of the message


def _bag_root(path: Path) -> Path | None:
    """The path `rosbags` opens for `path`, or None when it is not a bag."""
    if path.is_file() and path.suffix == ".bag":
        with path.open("rb") as handle:
            return path if handle.read(len(ROS1_MAGIC)) == ROS1_MAGIC else None
    if path.is_dir() and (path / "metadata.yaml").is_file():
        return path
    if path.is_file() and path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        return path.parent
    return None


def is_bag(path: str | Path) -> bool:
    """True for a ROS 1 `.bag` file or a ROS 2 bag folder (or one of its storage files)."""
    return _bag_root(Path(path)) is not None


def _open(path: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    root = _bag_root(path)
    if root is None:
        raise LabelError(
            f"{path} is not a ROS bag: give a ROS 1 .bag file or a ROS 2 bag folder with metadata.yaml"
        )
    # ROS 1 bags carry their message definitions; ROS 2 bags may not, so default to Humble's.
    reader = AnyReader([root], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    try:
        reader.open()
    except Exception as error:  # rosbags raises its own reader errors for damaged files
        raise LabelError(f"cannot read bag {path}: {error}; check that the file is complete") from error
    return reader


def _yaw(q) -> float:
    """Rotation about z of a quaternion (x, y, z, w)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _pose_of(message, msgtype: str):
    pose = message.pose.pose if msgtype != "geometry_msgs/msg/PoseStamped" else message.pose
    return pose.position.x, pose.position.y, _yaw(pose.orientation)


def _stamp_ns(message, fallback_ns: int) -> int:
    header = getattr(message, "header", None)
    if header is None:
        return fallback_ns
    stamp = header.stamp
    nanosec = getattr(stamp, "nanosec", getattr(stamp, "nsec", 0))
    value = int(stamp.sec) * 1_000_000_000 + int(nanosec)
    return value or fallback_ns


class _PoseTrack:
    """Poses over time; `at(t)` interpolates x, y and (unwrapped) yaw between neighbours."""

    def __init__(self, times_ns: list[int], poses: list[tuple[float, float, float]]) -> None:
        order = np.argsort(np.asarray(times_ns, dtype=np.int64), kind="stable")
        self.t = np.asarray(times_ns, dtype=np.float64)[order] / 1e9  # [N] seconds
        xyz = np.asarray(poses, dtype=np.float64).reshape(-1, 3)[order]  # [N, 3]
        self.x, self.y = xyz[:, 0], xyz[:, 1]
        self.yaw = np.unwrap(xyz[:, 2])

    def at(self, time_ns: int) -> tuple[float, float, float] | None:
        if len(self.t) == 0:
            return None
        t = time_ns / 1e9
        if np.min(np.abs(self.t - t)) > MAX_POSE_GAP_S:
            return None
        yaw = float(np.interp(t, self.t, self.yaw))
        yaw = math.atan2(math.sin(yaw), math.cos(yaw))
        return float(np.interp(t, self.t, self.x)), float(np.interp(t, self.t, self.y)), yaw


def _encode(message, msgtype: str, topic: str) -> bytes:
    """JPEG/PNG bytes of an image message."""
    if msgtype == "sensor_msgs/msg/CompressedImage":
        data = bytes(message.data)
        if data[:3] == b"\xff\xd8\xff" or data[:8] == b"\x89PNG\r\n\x1a\n":
            return data
        raise LabelError(
            f"{topic}: compressed image format {message.format!r} is not JPEG or PNG; "
            "republish the topic as JPEG/PNG or as raw sensor_msgs/Image"
        )
    encoding = message.encoding.lower()
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3}
    if encoding not in channels:
        raise LabelError(
            f"{topic}: image encoding {message.encoding!r} is not supported; use rgb8, bgr8, "
            "rgba8, bgra8 or mono8"
        )
    c = channels[encoding]
    rows = np.frombuffer(bytes(message.data), dtype=np.uint8).reshape(message.height, message.step)
    pixels = rows[:, : message.width * c].reshape(message.height, message.width, c)
    # OpenCV writes BGR; turn RGB-ordered encodings around before encoding.
    convert = {"rgb8": cv2.COLOR_RGB2BGR, "rgba8": cv2.COLOR_RGBA2BGRA}.get(encoding)
    if convert is not None:
        pixels = cv2.cvtColor(pixels, convert)
    ok, png = cv2.imencode(".png", pixels)
    if not ok:
        raise LabelError(f"{topic}: could not encode a {message.width}x{message.height} image as PNG")
    return png.tobytes()


def _iso(time_ns: int) -> str:
    return datetime.fromtimestamp(time_ns / 1e9, tz=timezone.utc).isoformat()


def read_bag(
    path: str | Path, topic: str | None, fps: float = 1.0, pose_topic: str | None = None
) -> Iterator[BagFrame]:
    """Yield the images of `topic` at `fps` frames per second, each with its pose.

    An empty `topic` means the bag's only image topic; `pose_topic=None` picks the bag's
    localisation or odometry topic when it has one.
    """
    if not fps > 0:
        raise LabelError(f"--fps must be a positive number of frames per second, got {fps}")
    path = Path(path)
    reader = _open(path)
    try:
        by_topic = {c.topic: c for c in reader.connections}
        image_topics = sorted(c.topic for c in reader.connections if c.msgtype in IMAGE_TYPES)
        if not topic and len(image_topics) == 1:
            topic = image_topics[0]  # no topic given and there is only one: that one
        image_conn = by_topic.get(topic)
        if image_conn is None or image_conn.msgtype not in IMAGE_TYPES:
            raise LabelError(
                f"{path}: no image topic {topic!r}; the bag's image topics are "
                f"{', '.join(image_topics) or 'none'} (pass one with --topic)"
            )
        pose_conns = _pose_connections(reader, path, pose_topic)
        track = _read_poses(reader, pose_conns)
        period_ns = int(round(1e9 / fps))
        next_ns: int | None = None
        for connection, bag_ns, raw in reader.messages(connections=[image_conn]):
            if next_ns is None:
                next_ns = bag_ns
            if bag_ns < next_ns:
                continue
            # Frames are due on a fixed grid from the first one, so the rate holds on average
            # even when the camera's period does not divide the sampling period.
            next_ns += period_ns * ((bag_ns - next_ns) // period_ns + 1)
            message = reader.deserialize(raw, connection.msgtype)
            stamp = _stamp_ns(message, bag_ns)
            yield BagFrame(
                image_bytes=_encode(message, connection.msgtype, topic),
                captured_at=_iso(stamp),
                pose=track.at(stamp),
                topic=topic,
                timestamp_ns=bag_ns,
            )
    finally:
        reader.close()


def _pose_connections(reader, path: Path, pose_topic: str | None) -> list:
    if pose_topic is not None:
        chosen = [c for c in reader.connections if c.topic == pose_topic]
        if not chosen or chosen[0].msgtype not in POSE_TYPES:
            found = sorted(c.topic for c in reader.connections if c.msgtype in POSE_TYPES)
            raise LabelError(
                f"{path}: no pose topic {pose_topic!r}; the bag's odometry/localisation topics "
                f"are {', '.join(found) or 'none'}"
            )
        return chosen
    for msgtype in POSE_TYPES:
        chosen = sorted((c for c in reader.connections if c.msgtype == msgtype), key=lambda c: c.topic)
        if chosen:
            return chosen[:1]
    return []


def _read_poses(reader, connections: list) -> _PoseTrack:
    times: list[int] = []
    poses: list[tuple[float, float, float]] = []
    if connections:
        for connection, bag_ns, raw in reader.messages(connections=connections):
            message = reader.deserialize(raw, connection.msgtype)
            times.append(_stamp_ns(message, bag_ns))
            poses.append(_pose_of(message, connection.msgtype))
    return _PoseTrack(times, poses)
