"""Read simulated drives back with the third-party libraries themselves (not vegetrack's readers)."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np

IMAGE_TOPIC = "/camera/down/image_raw/compressed"


def read_images(outdir: Path, fmt: str) -> list[tuple[int, bytes]]:
    """(t_ns, JPEG bytes) of every camera message, in file order."""
    if fmt == "mcap":
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with open(outdir / "drive.mcap", "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            out = []
            for _schema, _channel, message, ros in reader.iter_decoded_messages(topics=[IMAGE_TOPIC]):
                stamp = ros.header.stamp.sec * 1_000_000_000 + ros.header.stamp.nanosec
                assert stamp == message.log_time
                out.append((message.log_time, bytes(ros.data)))
            return out
    if fmt in ("ros2bag", "ros1bag"):
        from rosbags.highlevel import AnyReader

        path = outdir / ("drive" if fmt == "ros2bag" else "drive.bag")
        with AnyReader([path]) as reader:
            conns = [c for c in reader.connections if c.topic == IMAGE_TOPIC]
            out = []
            for conn, t, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                assert stamp == t
                out.append((t, bytes(msg.data)))
            return out
    with open(outdir / "images" / "timestamps.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [(int(r["t_ns"]), (outdir / "images" / f"{int(r['frame']):06d}.jpg").read_bytes()) for r in rows]


def decode(jpeg: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    return img
