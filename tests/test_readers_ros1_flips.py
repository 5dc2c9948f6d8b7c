"""Every flipped byte of a ROS 1 bag's record headers costs at most the chunk it lies in: no other frame is
lost or renumbered, and a flip outside the bag header and the first chunk never fails the drive."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from test_readers_ros1 import write_bag

from replay.drive import open_drive
from replay.readers.ros1bag import records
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
