"""Bare MCAP drives: round trip, selection, topic choice, damage, odd topics."""

from __future__ import annotations

import subprocess
import sys

import cv2
import lz4.frame as lz4_frame
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer as Ros2Writer
from readers_helpers import COMPRESSED_IMAGE, IMAGE_TOPIC, frame_image, jpeg, stamp, write_ros2_mcap

from replay.drive import open_drive
from replay.records import Selection
from tracking.errors import DriveError, TopicError, Warnings

T0 = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def drive30(tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap") / "drive.mcap"
    datas = write_ros2_mcap(path, frames=30, chunk_size=20_000)
    return path, datas


def quiet() -> Warnings:
    return Warnings(echo=False)


def test_round_trip_frames_odometry_sprays(drive30):
    path, datas = drive30
    d = open_drive(path, quiet())
    assert d.format == "mcap" and d.profile == "ros2"
    kinds = {t.name: t.kind for t in d.topics()}
    assert kinds == {IMAGE_TOPIC: "image", "/odom": "odometry", "/sprayer/events": "sprayer"}
    assert next(t for t in d.topics() if t.name == IMAGE_TOPIC).count == 30
    frames = list(d.frames())
    assert [f.index for f in frames] == list(range(30))
    assert [f.t_ns for f in frames] == [T0 + round(k * 1e9 / 15) for k in range(30)]
    for f, data in zip(frames, datas, strict=True):
        assert f.data == data and f.media_type == "image/jpeg" and f.topic == IMAGE_TOPIC
        assert np.array_equal(f.image, cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR))
    odom = list(d.odometry())
    assert len(odom) == 30 and odom[4].x == pytest.approx(0.1) and odom[4].yaw == pytest.approx(0.04)
    sprays = list(d.sprays())
    assert [(s.nozzle, s.dose_ml) for s in sprays] == [(k % 3, 0.5 + k) for k in range(30) if k % 5 == 2]
    st = d.stats
    assert st.frames_read == 30 and st.frames_damaged == 0 and st.chunks_skipped == 0


def test_selection_keeps_stream_indices(drive30):
    path, _ = drive30
    d = open_drive(path, quiet())
    # 15 fps: [1.0 s, 1.6 s) holds frames 15..23; every 3rd of those
    got = [f.index for f in d.frames(selection=Selection(start_s=1.0, end_s=1.6, every=3))]
    assert got == [15, 18, 21]
    assert [f.index for f in d.frames(selection=Selection(every=10))] == [0, 10, 20]


def test_two_image_topics_need_a_choice(tmp_path):
    path = tmp_path / "two.mcap"
    write_ros2_mcap(path, frames=5, topics=("/cam/a", "/cam/b"), odom=False, sprays=False)
    d = open_drive(path, quiet())
    with pytest.raises(TopicError, match="/cam/a, /cam/b"):
        d.image_topic()
    assert [f.topic for f in d.frames("/cam/b")] == ["/cam/b"] * 5
    with pytest.raises(TopicError, match="no topic /cam/c"):
        list(d.frames("/cam/c"))


def _chunk_spans(path):
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length) for c in summary.chunk_indexes)


def test_truncated_file_recovers_complete_chunks(drive30, tmp_path):
    path, datas = drive30
    data = path.read_bytes()
    spans = _chunk_spans(path)
    cut = (spans[2][0] + spans[2][1]) // 2  # inside the third chunk
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[:cut])
    w = quiet()
    d = open_drive(bad, w)
    frames = list(d.frames())
    with open(path, "rb") as fh:  # what the first two chunks hold, by the intact file's index
        summary = make_reader(fh).get_summary()
    ends = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    last_t = ends[1].message_end_time
    assert [f.index for f in frames] == [k for k in range(30) if T0 + round(k * 1e9 / 15) <= last_t]
    assert frames and all(f.data == datas[f.index] for f in frames)
    assert d.stats.messages_recovered > 0 and w.counts.get("truncated") == 1
    assert str(bad) in w.messages[0] and "offset" in w.messages[0]


def test_flipped_byte_skips_only_its_chunk(drive30, tmp_path):
    path, _ = drive30
    data = bytearray(path.read_bytes())
    spans = _chunk_spans(path)
    data[(spans[1][0] + spans[1][1]) // 2] ^= 0x5A  # inside the second chunk's payload
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(data))
    w = quiet()
    d = open_drive(bad, w)
    got = [f.index for f in d.frames()]
    lost = sorted(set(range(30)) - set(got))
    assert 0 < len(lost) < 15 and lost == list(range(lost[0], lost[-1] + 1))  # one chunk, numbers kept
    assert got[0] == 0 and got[-1] == 29
    assert d.stats.chunks_skipped == 1 and w.counts.get("chunk_crc") == 1
    info = d.info()
    assert info["damage"]["chunks_skipped"] == 1
    img = next(t for t in info["topics"] if t["name"] == IMAGE_TOPIC)
    assert img["count"] == len(got) and img["indexed_count"] == 30


def test_undecodable_image_is_skipped_and_counted(tmp_path):
    path = tmp_path / "bad_jpeg.mcap"
    with open(path, "wb") as fh:
        w = Ros2Writer(fh, compression=CompressionType.NONE)
        s = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED_IMAGE)
        for k in range(6):
            data = b"\xff\xd8\xff garbage" if k == 3 else jpeg(frame_image(k))
            msg = {"header": {"stamp": stamp(T0 + k), "frame_id": "c"}, "format": "jpeg", "data": data}
            w.write_message(IMAGE_TOPIC, s, msg, log_time=T0 + k)
        w.finish()
    warns = quiet()
    d = open_drive(path, warns)
    assert [f.index for f in d.frames()] == [0, 1, 2, 4, 5]
    assert d.stats.frames_damaged == 1 and d.stats.reasons == {"corrupt_jpeg": 1}
    assert "frame 3" in warns.messages[0] and IMAGE_TOPIC in warns.messages[0]


def test_unparsable_schema_on_another_topic_does_not_stop_images(tmp_path):
    path = tmp_path / "odd.mcap"
    with open(path, "wb") as fh:
        w = Ros2Writer(fh, compression=CompressionType.NONE)
        s = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED_IMAGE)
        raw = w._writer  # a channel whose schema no parser accepts, and a wrong_format one
        bad_schema = raw.register_schema("pkg/srv/Thing_Event", "ros2msg", b"int32 a\n---\nint32 b\n???")
        c1 = raw.register_channel("/service/_event", "cdr", bad_schema)
        c2 = raw.register_channel("/weird", "wrong_format", bad_schema)
        for k in range(4):
            msg = {"header": {"stamp": stamp(T0 + k), "frame_id": "c"}, "format": "jpeg", "data": jpeg(frame_image(k))}
            w.write_message(IMAGE_TOPIC, s, msg, log_time=T0 + k)
            raw.add_message(c1, log_time=T0 + k, data=b"\x00\x01\x00\x00", publish_time=T0 + k)
            raw.add_message(c2, log_time=T0 + k, data=b"zz", publish_time=T0 + k)
        w.finish()
    d = open_drive(path, quiet())
    assert len(list(d.frames())) == 4
    assert {t.name for t in d.topics()} == {IMAGE_TOPIC, "/service/_event", "/weird"}


def test_empty_and_foreign_files_are_drive_errors(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(DriveError, match="empty"):
        open_drive(empty, quiet())
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap at all, sorry")
    with pytest.raises(DriveError, match="not an MCAP"):
        open_drive(junk, quiet())
    with pytest.raises(DriveError, match="no such file"):
        open_drive(tmp_path / "missing.mcap", quiet())
    nomsg = tmp_path / "nomsg.mcap"
    with open(nomsg, "wb") as fh:
        w = Ros2Writer(fh)
        w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED_IMAGE)
        w.finish()
    with pytest.raises(DriveError, match="no topics and no messages"):
        open_drive(nomsg, quiet())


def test_no_image_topic_is_a_topic_error(tmp_path):
    path = tmp_path / "odom_only.mcap"
    write_ros2_mcap(path, frames=3, topics=())
    d = open_drive(path, quiet())
    with pytest.raises(TopicError, match="no image topic"):
        list(d.frames())
    assert len(list(d.odometry())) == 3


def test_info_cli_text_json_and_errors(drive30, tmp_path):
    path, _ = drive30
    run = [sys.executable, "-m", "replay.cli", "info"]
    text = subprocess.run([*run, str(path)], capture_output=True, text=True, check=False)
    assert text.returncode == 0, text.stderr
    assert "[image]" in text.stdout and "[odometry]" in text.stdout and "[sprayer]" in text.stdout
    js = subprocess.run([*run, str(path), "--json"], capture_output=True, text=True, check=False)
    import json

    info = json.loads(js.stdout)
    assert info["format"] == "mcap" and info["messages"] == 66 and info["damage"]["problems"] == []
    empty = tmp_path / "e.mcap"
    empty.write_bytes(b"")
    bad = subprocess.run([*run, str(empty)], capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr


@pytest.mark.parametrize("compression", [CompressionType.LZ4, CompressionType.ZSTD])
def test_compressed_chunks_round_trip(tmp_path, compression):
    path = tmp_path / "c.mcap"
    datas = write_ros2_mcap(path, frames=20, chunk_size=12_000, compression=compression)
    d = open_drive(path, quiet())
    assert [f.data for f in d.frames()] == datas
    assert len(list(d.odometry())) == 20 and d.stats.chunks_skipped == 0


@pytest.mark.parametrize("linked", [True, False])
@pytest.mark.parametrize("block_size", [lz4_frame.BLOCKSIZE_MAX64KB, lz4_frame.BLOCKSIZE_MAX1MB])
@pytest.mark.parametrize("checksums", [False, True])
def test_lz4_frames_decompress_into_a_buffer(linked, block_size, checksums):
    from replay.readers.chunkbuf import lz4_frame_into

    rng = np.random.default_rng(0)
    data = b"".join([rng.bytes(70_000), b"abc" * 60_000, rng.bytes(1000), bytes(200_000)])
    src = lz4_frame.compress(
        data, block_size=block_size, block_linked=linked, content_checksum=checksums, block_checksum=checksums
    )
    out = bytearray(len(data))
    assert lz4_frame_into(memoryview(src), memoryview(out)) == len(data) and bytes(out) == data
    with pytest.raises(ValueError):
        lz4_frame_into(memoryview(src), memoryview(bytearray(len(data) - 1)))


def test_raw_sensor_msgs_image_topic(tmp_path):
    from readers_helpers import IMAGE

    path = tmp_path / "raw.mcap"
    with open(path, "wb") as fh:
        w = Ros2Writer(fh, compression=CompressionType.LZ4)
        s = w.register_msgdef("sensor_msgs/msg/Image", IMAGE)
        for k in range(3):
            img = frame_image(k)
            msg = {
                "header": {"stamp": stamp(T0 + k), "frame_id": "c"},
                "height": img.shape[0],
                "width": img.shape[1],
                "encoding": "rgb8",
                "is_bigendian": 0,
                "step": img.shape[1] * 3,
                "data": img[:, :, ::-1].tobytes(),
            }
            w.write_message("/camera/image_raw", s, msg, log_time=T0 + k)
        w.finish()
    frames = list(open_drive(path, quiet()).frames())
    assert [f.index for f in frames] == [0, 1, 2] and all(f.data is None for f in frames)
    assert all(np.array_equal(f.image, frame_image(f.index)) for f in frames)


def test_unindexed_file_keeps_frame_numbers_past_a_bad_chunk(drive30, tmp_path):
    path, datas = drive30
    spans = _chunk_spans(path)
    data = bytearray(path.read_bytes()[: spans[-1][1]])  # cut after the last chunk: no summary, no footer
    data[(spans[1][0] + spans[1][1]) // 2] ^= 0x33
    bad = tmp_path / "cut_flip.mcap"
    bad.write_bytes(bytes(data))
    w = quiet()
    d = open_drive(bad, w)
    frames = list(d.frames())
    got = [f.index for f in frames]
    lost = sorted(set(range(30)) - set(got))
    assert lost and lost == list(range(lost[0], lost[-1] + 1)) and got[-1] == 29
    assert all(f.data == datas[f.index] for f in frames)
    assert w.counts.get("chunk_crc") == 1


def test_a_damaged_lz4_chunk_right_after_the_magic_is_a_drive_error_not_a_crash(tmp_path):
    import struct

    compression = b"lz4"
    data = b"\x04\x22\x4d\x18" + b"\x68\x40" + bytes(range(40))  # an lz4 frame's magic, then damage
    body = struct.pack("<QQQI", T0, T0, 4096, 0) + struct.pack("<I", len(compression)) + compression
    body += struct.pack("<Q", len(data)) + data
    path = tmp_path / "bad.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + b"\x06" + struct.pack("<Q", len(body)) + body + b"\x89MCAP0\r\n")
    with pytest.raises(DriveError):
        d = open_drive(path, quiet())
        list(d.frames())
