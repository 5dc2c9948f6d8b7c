"""Every flipped byte of a ROS 1 bag's record headers costs at most the chunk it lies in: no other frame is
lost or renumbered, and a flip outside the bag header and the first chunk never fails the drive."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from test_readers_ros1 import write_bag

from replay.drive import open_drive
from replay.readers.ros1bag import records
from replay.readers.ros1records import field_time
from tracking.errors import VegetrackError, Warnings

FRAMES = 6


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """The bytes of a 6-frame bag (one chunk per frame), its JPEGs, and (start, end) of its top-level records."""
    path = tmp_path_factory.mktemp("flips") / "base.bag"
    datas = write_bag(path, FRAMES)
    data = path.read_bytes()
    spans = []
    for off, h, body in records(data, 13):
        (hlen,) = struct.unpack_from("<I", data, off)
        spans.append((off, off + 8 + hlen + len(body), h["op"][0]))
    return data, datas, spans


def _frames(path: Path, data: bytes) -> list[tuple[int, bytes]] | VegetrackError:
    path.write_bytes(data)
    try:
        return [(f.index, f.data) for f in open_drive(path, Warnings(echo=False)).frames()]
    except VegetrackError as e:
        return e


def test_every_flip_of_a_chunk_its_index_and_the_bag_index_loses_at_most_that_chunk(bag, tmp_path):
    """Each byte of chunk 2's record header and its message record's header, of the index data record after it,
    of its chunk info and of the index's connection record (header and the first 120 bytes of its data), flipped
    by two masks. Found by /work/briefs/fuzz_ros1.py: a damaged chunk info lost its chunk or renumbered the
    frames after it, a damaged message header (connection, time) renumbered later frames, and a damaged
    connection record in the index failed the whole drive."""
    data, datas, spans = bag
    chunks = [(a, b) for a, b, op in spans if op == 5]
    infos = [(a, b) for a, b, op in spans if op == 6]
    conn = next((a, b) for a, b, op in spans if op == 7)
    regions = [
        (chunks[2][0], chunks[2][0] + 110),  # chunk header, then its message record's header
        (chunks[2][1], chunks[3][0]),  # the index data record after it
        infos[2],
        (conn[0], min(conn[1], conn[0] + 190)),
    ]
    path = tmp_path / "flipped.bag"
    for lo, hi in regions:
        for pos in range(lo, hi):
            hit = {2} if chunks[2][0] <= pos < chunks[2][1] else set()
            for mask in (1, 128):
                bad = bytearray(data)
                bad[pos] ^= mask
                got = _frames(path, bytes(bad))
                assert not isinstance(got, VegetrackError), (pos, mask, got)
                assert set(range(FRAMES)) - {k for k, _ in got} <= hit, (pos, mask)
                assert all(k < FRAMES and b == datas[k] for k, b in got if k not in hit), (pos, mask)


@pytest.mark.parametrize("compression", [None, "lz4"])
def test_a_flip_in_the_bag_header_fails_the_drive_or_costs_no_frame(tmp_path, compression):
    """Each byte of the bag header record's header (index position, counts) and its data length, flipped by
    three masks. Found by fuzz_ros1.py: a connection count one too low dropped the last chunk on main; an
    index position moved into the last chunk of an lz4 bag lost that chunk (an index that is not there at
    all is now no index)."""
    path = tmp_path / "base.bag"
    from rosbags.rosbag1 import Writer as Bag1Writer

    comp = Bag1Writer.CompressionFormat.LZ4 if compression else None
    datas = write_bag(path, FRAMES, compression=comp)
    data = path.read_bytes()
    (hlen,) = struct.unpack_from("<I", data, 13)
    flipped = tmp_path / "flipped.bag"
    for pos in range(17, 13 + 8 + hlen):
        for mask in (1, 2, 128):
            bad = bytearray(data)
            bad[pos] ^= mask
            got = _frames(flipped, bytes(bad))
            if not isinstance(got, VegetrackError):
                assert got == list(enumerate(datas)), (pos, mask)


def _two_topic_bag(path: Path, frames: int) -> tuple[list[bytes], list[int]]:
    """A bag of frames and two notes a frame (another connection), about three frames a chunk."""
    import numpy as np
    from readers_helpers import IMAGE_TOPIC, frame_image, jpeg
    from rosbags.rosbag1 import Writer as Bag1Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    header, stamp = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    image, note = store.types["sensor_msgs/msg/CompressedImage"], store.types["std_msgs/msg/String"]
    datas, times = [], []
    bag = Bag1Writer(path)
    bag.chunk_threshold = 3500
    with bag:
        notes = bag.add_connection("/note", "std_msgs/msg/String", typestore=store)
        images = bag.add_connection(IMAGE_TOPIC, "sensor_msgs/msg/CompressedImage", typestore=store)
        for k in range(frames):
            t = 1_700_000_000_000_000_000 + k * 66_666_667
            for j in range(2):
                bag.write(
                    notes, t - 20_000_000 + j * 10_000_000, store.serialize_ros1(note(data=f"{k}{j}"), note.__msgtype__)
                )
            data = jpeg(frame_image(k))
            datas.append(data)
            times.append(t)
            head = header(seq=k, stamp=stamp(sec=t // 10**9, nanosec=t % 10**9), frame_id="cam")
            msg = image(header=head, format="jpeg", data=np.frombuffer(data, np.uint8))
            bag.write(images, t, store.serialize_ros1(msg, image.__msgtype__))
    return datas, times


@pytest.mark.parametrize("indexed", [True, False])
def test_every_flip_of_the_message_headers_of_a_chunk_of_two_topics_loses_at_most_that_chunk(tmp_path, indexed):
    """Each byte of the message record headers inside the second chunk (flipped by 128: another connection,
    a time seconds away) and of the index data records after it (flipped by 1). A message header that
    disagrees with the chunk's index data, where the chunk info confirms the index data, takes the index's
    connection and time; a damaged index data record is outvoted by the messages and the chunk info. Without
    the bag's index (cut off: a recording that stopped before writing it) the other messages vote instead."""
    path = tmp_path / "two.bag"
    datas, times = _two_topic_bag(path, 9)
    data = path.read_bytes()
    if not indexed:
        data = data[: int.from_bytes(next(records(data, 13))[1]["index_pos"], "little")]
    tops = [
        (off, off + 8 + struct.unpack_from("<I", data, off)[0] + len(body), h, body)
        for off, h, body in records(data, 13)
    ]
    chunks = [i for i, r in enumerate(tops) if r[2]["op"] == b"\x05"]
    _off, end, _h, body = tops[chunks[1]]
    base = end - len(body)  # where the chunk's (uncompressed) records start
    inner = [(base + p, base + p + 4 + struct.unpack_from("<I", body, p)[0]) for p, _rh, _d in records(body)]
    index = [(a, b) for a, b, h, _d in tops[chunks[1] + 1 : chunks[2]]]
    assert len(inner) >= 6 and len(index) == 2
    stamps = {field_time(rh, "time") for _p, rh, _d in records(body)}
    held = {k for k, t in enumerate(times) if t in stamps}  # the frames of the chunk
    flipped = tmp_path / "flipped.bag"
    for regions, mask, hit in ((inner, 128, held), (index, 1, set())):
        for lo, hi in regions:
            for pos in range(lo, hi):
                bad = bytearray(data)
                bad[pos] ^= mask
                got = _frames(flipped, bytes(bad))
                assert not isinstance(got, VegetrackError), (pos, mask, got)
                assert set(range(len(datas))) - {k for k, _ in got} <= hit, (pos, mask)
                assert all(k < len(datas) and b == datas[k] for k, b in got if k not in hit), (pos, mask)
