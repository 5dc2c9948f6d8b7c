"""Writers of a simulated drive: MCAP (ROS 2 CDR), ROS 2 bag folder, ROS 1 bag, image folder.

All share one interface: a context manager with ``image``, ``odom`` and ``spray`` methods, fed in
time order. Messages are built and serialized with rosbags' typestores; log time = header stamp.
"""

from __future__ import annotations

import csv
from pathlib import Path
from types import TracebackType
from typing import ClassVar, Protocol

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import Connection
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from replay.simulate.config import IMAGE_TOPIC, ODOM_TOPIC, SPRAY_TOPIC

IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
ODOM_TYPE = "nav_msgs/msg/Odometry"
SPRAY_TYPE = "vegetrack_msgs/msg/SprayEvent"
SPRAY_MSG_ROS2 = "builtin_interfaces/Time stamp\nint32 nozzle\nfloat64 dose_ml\n"
SPRAY_MSG_ROS1 = "time stamp\nint32 nozzle\nfloat64 dose_ml\n"
CAMERA_FRAME = "camera_down"


class RosMessage(Protocol):
    """A message built from a typestore's classes (rosbags declares its ``Msg`` only for type checkers)."""

    __msgtype__: ClassVar[str]


def typestore(ros: int) -> Typestore:
    """A typestore of ROS 2 Humble or ROS 1 Noetic types, plus the sprayer's event message."""
    store = get_typestore(Stores.ROS2_HUMBLE if ros == 2 else Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(SPRAY_MSG_ROS2 if ros == 2 else SPRAY_MSG_ROS1, SPRAY_TYPE))
    return store


class _Messages:
    """Builds the three message kinds for one ROS version."""

    def __init__(self, ros: int) -> None:
        self.ros = ros
        self.store = typestore(ros)
        t = self.store.types
        self.Time, self.Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self._seq = {IMAGE_TOPIC: 0, ODOM_TOPIC: 0}

    def _header(self, topic: str, t_ns: int, frame_id: str) -> RosMessage:
        stamp = self.Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))
        if self.ros == 1:
            self._seq[topic] += 1
            return self.Header(seq=self._seq[topic] - 1, stamp=stamp, frame_id=frame_id)
        return self.Header(stamp=stamp, frame_id=frame_id)

    def image(self, t_ns: int, jpeg: bytes) -> RosMessage:
        cls = self.store.types[IMAGE_TYPE]
        return cls(
            header=self._header(IMAGE_TOPIC, t_ns, CAMERA_FRAME), format="jpeg", data=np.frombuffer(jpeg, np.uint8)
        )

    def odom(self, t_ns: int, x: float, y: float, yaw: float, speed: float) -> RosMessage:
        t = self.store.types
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
            ),
        )
        cov = np.zeros(36, np.float64)
        cov[[0, 7, 35]] = (4e-6, 4e-6, 1e-6)
        twist = t["geometry_msgs/msg/Twist"](
            linear=t["geometry_msgs/msg/Vector3"](x=float(speed), y=0.0, z=0.0),
            angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        )
        return t[ODOM_TYPE](
            header=self._header(ODOM_TOPIC, t_ns, "odom"),
            child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov.copy()),
        )

    def spray(self, t_ns: int, nozzle: int, dose_ml: float) -> RosMessage:
        stamp = self.Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))
        return self.store.types[SPRAY_TYPE](stamp=stamp, nozzle=int(nozzle), dose_ml=float(dose_ml))

    def serialize(self, msg: RosMessage, msgtype: str) -> bytes:
        if self.ros == 2:
            return bytes(self.store.serialize_cdr(msg, msgtype))
        return bytes(self.store.serialize_ros1(msg, msgtype))


class DriveWriter:
    """Base: subclasses implement ``_open``, ``_write(topic, msgtype, t_ns, msg)``, ``_close``."""

    ros = 2

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.msgs = _Messages(self.ros)

    def __enter__(self) -> DriveWriter:
        self._open()
        return self

    def __exit__(self, exc_type: type | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self._close()

    def image(self, t_ns: int, frame: int, jpeg: bytes) -> None:
        self._write(IMAGE_TOPIC, IMAGE_TYPE, t_ns, self.msgs.image(t_ns, jpeg))

    def odom(self, t_ns: int, x: float, y: float, yaw: float, speed: float) -> None:
        self._write(ODOM_TOPIC, ODOM_TYPE, t_ns, self.msgs.odom(t_ns, x, y, yaw, speed))

    def spray(self, t_ns: int, nozzle: int, dose_ml: float) -> None:
        self._write(SPRAY_TOPIC, SPRAY_TYPE, t_ns, self.msgs.spray(t_ns, nozzle, dose_ml))

    def _open(self) -> None:
        raise NotImplementedError

    def _write(self, topic: str, msgtype: str, t_ns: int, msg: RosMessage) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError


class McapDriveWriter(DriveWriter):
    """``drive.mcap``: ROS 2 profile, ros2msg schemas, CDR messages, lz4 chunks."""

    def _open(self) -> None:
        self._fh = open(self.path, "wb")  # noqa: SIM115 (closed in _close, called by __exit__)
        self._w = McapWriter(self._fh, compression=CompressionType.LZ4)
        self._w.start(profile="ros2", library="vegetrack-sim")
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}

    def _channel(self, topic: str, msgtype: str) -> int:
        if topic not in self._channels:
            msgdef, _ = self.msgs.store.generate_msgdef(msgtype, ros_version=2)
            schema = self._w.register_schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())
            self._channels[topic] = self._w.register_channel(topic=topic, message_encoding="cdr", schema_id=schema)
            self._seq[topic] = 0
        return self._channels[topic]

    def _write(self, topic: str, msgtype: str, t_ns: int, msg: RosMessage) -> None:
        ch = self._channel(topic, msgtype)
        data = self.msgs.serialize(msg, msgtype)
        self._w.add_message(ch, log_time=int(t_ns), data=data, publish_time=int(t_ns), sequence=self._seq[topic])
        self._seq[topic] += 1

    def _close(self) -> None:
        self._w.finish()
        self._fh.close()


class _RosbagsWriter(DriveWriter):
    def _open(self) -> None:
        self._bag = self._make()
        self._bag.open()
        self._conns: dict[str, Connection] = {}

    def _make(self) -> Bag1Writer | Bag2Writer:
        raise NotImplementedError

    def _write(self, topic: str, msgtype: str, t_ns: int, msg: RosMessage) -> None:
        if topic not in self._conns:
            self._conns[topic] = self._bag.add_connection(topic, msgtype, typestore=self.msgs.store)
        self._bag.write(self._conns[topic], int(t_ns), self.msgs.serialize(msg, msgtype))

    def _close(self) -> None:
        self._bag.close()


class Ros2BagDriveWriter(_RosbagsWriter):
    """``drive/``: a ROS 2 bag folder (metadata.yaml + drive.mcap), rosbag2 version 9."""

    def _make(self) -> Bag2Writer:
        return Bag2Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)


class Ros1BagDriveWriter(_RosbagsWriter):
    """``drive.bag``: ROS 1 bag v2.0 with ROS 1 serialized messages."""

    ros = 1

    def _make(self) -> Bag1Writer:
        return Bag1Writer(self.path)


class FolderDriveWriter(DriveWriter):
    """``images/000000.jpg...`` and ``images/timestamps.csv`` (frame,t_ns). No odometry or sprays."""

    def _open(self) -> None:
        self.path.mkdir(parents=True, exist_ok=False)
        self._rows: list[tuple[int, int]] = []

    def image(self, t_ns: int, frame: int, jpeg: bytes) -> None:
        (self.path / f"{frame:06d}.jpg").write_bytes(jpeg)
        self._rows.append((frame, int(t_ns)))

    def odom(self, t_ns: int, x: float, y: float, yaw: float, speed: float) -> None:
        return None

    def spray(self, t_ns: int, nozzle: int, dose_ml: float) -> None:
        return None

    def _close(self) -> None:
        with open(self.path / "timestamps.csv", "w", newline="", encoding="ascii") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["frame", "t_ns"])
            w.writerows(self._rows)


WRITERS: dict[str, tuple[str, type[DriveWriter]]] = {
    "mcap": ("drive.mcap", McapDriveWriter),
    "ros2bag": ("drive", Ros2BagDriveWriter),
    "ros1bag": ("drive.bag", Ros1BagDriveWriter),
    "folder": ("images", FolderDriveWriter),
}
