"""Small drives written by hand for the reader tests (independent of the simulator)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer as Ros2Writer

SEP = "=" * 80 + "\n"
TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
DEPS_HEADER = f"{SEP}MSG: std_msgs/Header\n{HEADER}{SEP}MSG: builtin_interfaces/Time\n{TIME}"
COMPRESSED_IMAGE = "std_msgs/Header header\nstring format\nuint8[] data\n" + DEPS_HEADER
IMAGE = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\n"
    "uint8[] data\n" + DEPS_HEADER
)
ODOMETRY = (
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
    "geometry_msgs/TwistWithCovariance twist\n"
    + DEPS_HEADER
    + f"{SEP}MSG: geometry_msgs/PoseWithCovariance\nPose pose\nfloat64[36] covariance\n"
    + f"{SEP}MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n"
    + f"{SEP}MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
    + f"{SEP}MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
    + f"{SEP}MSG: geometry_msgs/TwistWithCovariance\nTwist twist\nfloat64[36] covariance\n"
    + f"{SEP}MSG: geometry_msgs/Twist\nVector3 linear\nVector3 angular\n"
    + f"{SEP}MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
)
SPRAY = f"builtin_interfaces/Time stamp\nint32 nozzle\nfloat64 dose_ml\n{SEP}MSG: builtin_interfaces/Time\n{TIME}"

IMAGE_TOPIC = "/camera/down/image_raw/compressed"


def frame_image(k: int, h: int = 48, w: int = 64) -> np.ndarray:
    """A BGR image whose content identifies frame ``k``."""
    img = np.zeros((h, w, 3), np.uint8)
    img[:, :, 0] = (k * 37) % 256
    img[:, :, 1] = np.arange(w, dtype=np.uint8)[None, :] * 3
    img[:, :, 2] = np.arange(h, dtype=np.uint8)[:, None] * 4
    cv2.putText(img, str(k), (4, h - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
    return img


def jpeg(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


def stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}


def write_ros2_mcap(
    path: Path,
    frames: int = 30,
    fps: float = 15.0,
    t0_ns: int = 1_700_000_000_000_000_000,
    chunk_size: int = 64 * 1024,
    compression: CompressionType = CompressionType.NONE,
    odom: bool = True,
    sprays: bool = True,
    topics: tuple[str, ...] = (IMAGE_TOPIC,),
) -> list[bytes]:
    """A ROS 2 MCAP with CompressedImage frames (+ Odometry, SprayEvent); returns the JPEG bytes written."""
    datas = []
    with open(path, "wb") as fh:
        w = Ros2Writer(fh, chunk_size=chunk_size, compression=compression)
        s_img = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED_IMAGE)
        s_odom = w.register_msgdef("nav_msgs/msg/Odometry", ODOMETRY)
        s_spray = w.register_msgdef("vegetrack_msgs/msg/SprayEvent", SPRAY)
        for k in range(frames):
            t = t0_ns + round(k * 1e9 / fps)
            data = jpeg(frame_image(k))
            datas.append(data)
            header = {"stamp": stamp(t), "frame_id": "camera"}
            for topic in topics:
                w.write_message(topic, s_img, {"header": header, "format": "jpeg", "data": data}, log_time=t)
            if odom:
                yaw = 0.01 * k
                pose = {
                    "position": {"x": 0.025 * k, "y": 0.001 * k, "z": 0.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)},
                }
                msg = {
                    "header": {"stamp": stamp(t + 1000), "frame_id": "odom"},
                    "child_frame_id": "base_link",
                    "pose": {"pose": pose, "covariance": [0.0] * 36},
                    "twist": {
                        "twist": {"linear": {"x": 0.0, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                        "covariance": [0.0] * 36,
                    },
                }
                w.write_message("/odom", s_odom, msg, log_time=t + 1000)
            if sprays and k % 5 == 2:
                w.write_message(
                    "/sprayer/events",
                    s_spray,
                    {"stamp": stamp(t + 2000), "nozzle": k % 3, "dose_ml": 0.5 + k},
                    log_time=t + 2000,
                )
        w.finish()
    return datas
