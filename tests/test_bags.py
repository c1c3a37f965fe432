"""ROS 1 and ROS 2 bags written here with `rosbags`, read back at 1 fps with odometry poses."""
from __future__ import annotations

import io
import math

import cv2
import numpy as np
import pytest
from PIL import Image
from rosbags.typesys import Stores, get_typestore

from labeling.bags import LabelError, is_bag, read_bag

CAMERA_HZ = 5      # images per second in the bag
ODOM_HZ = 20
SECONDS = 6


def _pixels(i: int) -> np.ndarray:
    """A 48x64 RGB image whose colour encodes its index (so frames can be told apart)."""
    image = np.zeros((48, 64, 3), dtype=np.uint8)
    image[..., 0] = (i * 5) % 256
    image[..., 1] = 128
    image[:, : i % 64, 2] = 255
    return image


def _true_pose(t: float) -> tuple[float, float, float]:
    """The robot drives along x at 0.5 m/s, turning at 0.2 rad/s."""
    return 0.5 * t, 0.1 * t, 0.2 * t


def _messages(store, ros1: bool, compressed: bool):
    """(topic, msgtype, timestamp_ns, message) in time order."""
    types = store.types
    Time = types["builtin_interfaces/msg/Time"]
    Header = types["std_msgs/msg/Header"]

    def header(t_ns: int):
        stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        if ros1:
            return Header(seq=0, stamp=stamp, frame_id="camera")
        return Header(stamp=stamp, frame_id="camera")

    start = 1_700_000_000 * 1_000_000_000
    out = []
    for i in range(SECONDS * CAMERA_HZ):
        t_ns = start + i * 1_000_000_000 // CAMERA_HZ
        pixels = _pixels(i)
        if compressed:
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR))
            msg = types["sensor_msgs/msg/CompressedImage"](
                header=header(t_ns), format="jpeg", data=np.frombuffer(jpeg.tobytes(), np.uint8)
            )
            out.append(("/camera/rgb/image_raw", "sensor_msgs/msg/CompressedImage", t_ns, msg))
        else:
            msg = types["sensor_msgs/msg/Image"](
                header=header(t_ns), height=48, width=64, encoding="rgb8", is_bigendian=0,
                step=64 * 3, data=pixels.reshape(-1),
            )
            out.append(("/camera/rgb/image_raw", "sensor_msgs/msg/Image", t_ns, msg))
    P, Q, V = (types[f"geometry_msgs/msg/{n}"] for n in ("Point", "Quaternion", "Vector3"))
    for j in range(SECONDS * ODOM_HZ):
        t_ns = start + j * 1_000_000_000 // ODOM_HZ
        x, y, yaw = _true_pose((t_ns - start) / 1e9)
        pose = types["geometry_msgs/msg/Pose"](
            position=P(x=x, y=y, z=0.0), orientation=Q(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        )
        twist = types["geometry_msgs/msg/Twist"](linear=V(x=0.5, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.2))
        msg = types["nav_msgs/msg/Odometry"](
            header=header(t_ns), child_frame_id="base_link",
            pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )
        out.append(("/odom", "nav_msgs/msg/Odometry", t_ns, msg))
    return sorted(out, key=lambda m: m[2]), start


def write_ros1(path, compressed=False):
    from rosbags.rosbag1 import Writer

    store = get_typestore(Stores.ROS1_NOETIC)
    messages, start = _messages(store, ros1=True, compressed=compressed)
    with Writer(path) as writer:
        conns = {}
        for topic, msgtype, t_ns, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], t_ns, store.serialize_ros1(msg, msgtype))
    return start


def write_ros2(path, compressed=False):
    from rosbags.rosbag2 import Writer

    store = get_typestore(Stores.ROS2_HUMBLE)
    messages, start = _messages(store, ros1=False, compressed=compressed)
    with Writer(path, version=9) as writer:
        conns = {}
        for topic, msgtype, t_ns, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], t_ns, store.serialize_cdr(msg, msgtype))
    return start


def _check_frames(frames, start_ns, lossless):
    # 6 s of 5 Hz images at 1 fps: frames at t = 0, 1, ..., 5.
    assert len(frames) == SECONDS
    for k, frame in enumerate(frames):
        assert frame.timestamp_ns == start_ns + k * 1_000_000_000
        assert frame.captured_at.startswith("2023-11-14T22:13:")
        image = np.asarray(Image.open(io.BytesIO(frame.image_bytes)).convert("RGB"))
        expected = _pixels(k * CAMERA_HZ)
        if lossless:
            assert np.array_equal(image, expected)
        else:
            assert np.abs(image.astype(int) - expected).mean() < 4
        x, y, yaw = frame.pose
        ex, ey, eyaw = _true_pose(float(k))
        assert (x, y, yaw) == pytest.approx((ex, ey, eyaw), abs=1e-6)


def test_ros1_bag_at_1_fps_with_odometry(tmp_path):
    path = tmp_path / "run.bag"
    start = write_ros1(path)
    assert is_bag(path)
    _check_frames(list(read_bag(path, "/camera/rgb/image_raw", fps=1)), start, lossless=True)


def test_ros2_bag_at_1_fps_with_odometry(tmp_path):
    path = tmp_path / "run_ros2"
    start = write_ros2(path)
    assert is_bag(path)
    frames = list(read_bag(path, "/camera/rgb/image_raw", fps=1))
    _check_frames(frames, start, lossless=True)
    assert frames[0].image_bytes.startswith(b"\x89PNG")


def test_compressed_images_pass_through_and_fps_two(tmp_path):
    path = tmp_path / "compressed.bag"
    write_ros1(path, compressed=True)
    frames = list(read_bag(path, "/camera/rgb/image_raw", fps=2))
    assert len(frames) == SECONDS * 2
    assert all(f.image_bytes.startswith(b"\xff\xd8\xff") for f in frames)
    _check_frames(list(read_bag(path, "/camera/rgb/image_raw", fps=1)), frames[0].timestamp_ns, lossless=False)


def test_bad_topic_and_not_a_bag(tmp_path):
    path = tmp_path / "run.bag"
    write_ros1(path)
    with pytest.raises(LabelError, match="image topics are /camera/rgb/image_raw"):
        list(read_bag(path, "/camera/depth", fps=1))
    with pytest.raises(LabelError, match="no pose topic '/amcl_pose'"):
        list(read_bag(path, "/camera/rgb/image_raw", fps=1, pose_topic="/amcl_pose"))
    with pytest.raises(LabelError, match="positive"):
        list(read_bag(path, "/camera/rgb/image_raw", fps=0))
    fake = tmp_path / "fake.bag"
    fake.write_bytes(b"not a bag at all")
    assert not is_bag(fake)
    assert not is_bag(tmp_path)
    with pytest.raises(LabelError, match="not a ROS bag"):
        list(read_bag(fake, "/camera/rgb/image_raw"))


@pytest.mark.parametrize("kind", ["ros1", "ros2"])
def test_doorqual_import_of_a_bag_stores_poses(tmp_path, capsys, kind):
    from app.cli import main
    from storage import Store

    bag = tmp_path / ("drive.bag" if kind == "ros1" else "drive_ros2")
    (write_ros1 if kind == "ros1" else write_ros2)(bag)
    data = str(tmp_path / "data")
    assert main(["env", "create", "lab", "--data", data]) == 0
    assert main(["import", str(bag), "--env", "lab", "--fps", "1", "--data", data]) == 0  # the only image topic
    capsys.readouterr()
    with Store.open(data) as store:
        captures = store.captures(store.environment("lab").id)
        assert len(captures) == SECONDS
        poses = sorted(c.pose for c in captures)
        assert [round(p[0], 6) for p in poses] == [0.5 * k for k in range(SECONDS)]
        assert all(c.captured_at and c.width == 64 and c.height == 48 for c in captures)
    # Importing the same bag again adds nothing (same bytes, same captures).
    assert main(["import", str(bag), "--env", "lab", "--data", data]) == 0
    with Store.open(data) as store:
        assert len(store.captures(store.environment("lab").id)) == SECONDS
