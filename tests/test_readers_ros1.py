"""ROS 1 bags read record by record: truncation recovered, damaged chunks skipped, corrupt JPEGs caught."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
import simplejpeg
from readers_helpers import IMAGE_TOPIC, frame_image, jpeg
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.typesys import Stores, get_typestore

from replay.cli import main
from replay.drive import open_drive
from replay.readers.ros1bag import records
from tracking.errors import Warnings

T0 = 1_700_000_000_000_000_000


def quiet() -> Warnings:
    return Warnings(echo=False)


def corrupt_in_scan(data: bytes) -> bytes:
    """``data`` with 4 bytes of its entropy-coded scan inverted such that OpenCV still returns an image
    (a garbage frame, no error) while libjpeg warns: the case the strict decoder must catch. (Not every
    corruption makes libjpeg warn: a flipped bit can still be valid entropy data; see README.)"""
    sos = data.index(b"\xff\xda")
    for at in range(sos + 40, len(data) - 8, 7):
        bad = bytearray(data)
        bad[at : at + 4] = bytes(b ^ 0xFF for b in bad[at : at + 4])
        if b"\xff" in bad[at - 1 : at + 5]:
            continue
        if cv2.imdecode(np.frombuffer(bytes(bad), np.uint8), cv2.IMREAD_COLOR) is None:
            continue
        try:
            simplejpeg.decode_jpeg(bytes(bad), strict=True)
        except ValueError:
            return bytes(bad)
    raise AssertionError("no silent corruption found")


def write_bag(path, frames: int, bad: dict[int, bytes] | None = None, compression=None) -> list[bytes]:
    """A ROS 1 bag of CompressedImage frames, one chunk each (rosbags' writer)."""
    store = get_typestore(Stores.ROS1_NOETIC)
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Compressed = store.types["sensor_msgs/msg/CompressedImage"]
    datas = []
    bag = Bag1Writer(path)
    if compression:
        bag.set_compression(compression)
    bag.chunk_threshold = 1  # every message closes its chunk
    with bag:
        conn = bag.add_connection(IMAGE_TOPIC, "sensor_msgs/msg/CompressedImage", typestore=store)
        for k in range(frames):
            t = T0 + k * 66_666_667
            data = (bad or {}).get(k) or jpeg(frame_image(k))
            datas.append(data)
            head = Header(seq=k, stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="cam")
            msg = Compressed(header=head, format="jpeg", data=np.frombuffer(data, np.uint8))
            bag.write(conn, t, store.serialize_ros1(msg, "sensor_msgs/msg/CompressedImage"))
    return datas


def chunk_offsets(data: bytes) -> list[int]:
    return [off for off, h, _d in records(data, 13) if h.get("op") == b"\x05"]


def test_an_intact_bag_reads_every_frame(tmp_path):
    path = tmp_path / "ok.bag"
    datas = write_bag(path, 6)
    d = open_drive(path, quiet())
    frames = list(d.frames())
    assert [f.index for f in frames] == list(range(6)) and [f.data for f in frames] == datas
    assert d.info()["damage"]["problems"] == []


@pytest.mark.parametrize("cut", [0.35, 0.6, 0.9])
def test_a_truncated_bag_gives_every_whole_chunk_before_the_cut(tmp_path, cut):
    whole = tmp_path / "whole.bag"
    datas = write_bag(whole, 8)
    raw = whole.read_bytes()
    n = int(len(raw) * cut)
    cut_bag = tmp_path / "cut.bag"
    cut_bag.write_bytes(raw[:n])
    complete = sum(1 for off in chunk_offsets(raw) if _end_of_record(raw, off) <= n)
    w = quiet()
    d = open_drive(cut_bag, w)
    got = [f.data for f in d.frames()]
    assert got == datas[:complete] and complete >= 1
    info = d.info()
    assert info["damage"]["truncated"] and info["damage"]["messages_recovered"] == complete
    assert any("truncated" in p and f"recovered {complete} messages" in p for p in info["damage"]["problems"])
    assert main(["info", str(cut_bag)]) == 0


def _end_of_record(raw: bytes, off: int) -> int:
    (hlen,) = struct.unpack_from("<I", raw, off)
    (dlen,) = struct.unpack_from("<I", raw, off + 4 + hlen)
    return off + 8 + hlen + dlen


def test_a_corrupt_jpeg_in_a_bag_is_a_damaged_frame(tmp_path):
    good = jpeg(frame_image(3))
    path = tmp_path / "flipped.bag"
    write_bag(path, 6, bad={3: corrupt_in_scan(good)})
    w = quiet()
    d = open_drive(path, w)
    assert [f.index for f in d.frames()] == [0, 1, 2, 4, 5]
    assert d.stats.frames_damaged == 1 and d.stats.reasons == {"corrupt_jpeg": 1}
    assert "frame 3" in w.messages[0] and "corrupt JPEG data" in w.messages[0]


def test_a_chunk_claiming_a_huge_size_is_skipped_not_allocated(tmp_path):
    path = tmp_path / "lz4.bag"
    write_bag(path, 4, compression=Bag1Writer.CompressionFormat.LZ4)
    raw = bytearray(path.read_bytes())
    off = chunk_offsets(bytes(raw))[1]
    at = raw.index(b"size=", off) + 5
    raw[at : at + 4] = struct.pack("<I", 0xFFFFFFF0)
    path.write_bytes(bytes(raw))
    d = open_drive(path, quiet())
    assert [f.index for f in d.frames()] == [0, 2, 3]  # the lost frame keeps its number (from the index)
    assert d.stats.chunks_skipped == 1 and d.stats.reasons.get("implausible_size") == 1
