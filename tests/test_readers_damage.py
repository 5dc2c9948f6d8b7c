"""Damage by hypothesis: truncation anywhere, flipped bytes anywhere. The reader never hangs, never raises
past the API (only VegetrackError), recovers every complete chunk, and keeps frame numbers right."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from readers_helpers import write_ros2_mcap

from replay.drive import open_drive
from tracking.errors import VegetrackError, Warnings

FRAMES = 24
T0 = 1_700_000_000_000_000_000
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A frames-only MCAP with small chunks, its bytes, JPEGs, and each chunk's (start, end, frame set)."""
    path = tmp_path_factory.mktemp("damage") / "base.mcap"
    datas = write_ros2_mcap(path, frames=FRAMES, chunk_size=8_000, odom=False, sprays=False)
    times = [T0 + round(k * 1e9 / 15) for k in range(FRAMES)]
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    chunks = []
    for c in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        held = {k for k, t in enumerate(times) if c.message_start_time <= t <= c.message_end_time}
        chunks.append((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length, held))
    assert len(chunks) >= 4
    return path.read_bytes(), datas, chunks


def _read(data: bytes):
    """(frames, stats, info) of a damaged file, or the VegetrackError it raised."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "damaged.mcap"
        path.write_bytes(data)
        try:
            d = open_drive(path, Warnings(echo=False))
            frames = [(f.index, f.data) for f in d.frames()]
            info = d.info()
        except VegetrackError as e:
            return e
        return frames, d.stats, info


@SETTINGS
@given(frac=st.floats(0.0, 1.0, exclude_max=True))
def test_truncation_recovers_every_complete_chunk(base, frac):
    data, datas, chunks = base
    cut = int(frac * len(data))
    got = _read(data[:cut])
    expected = sorted(k for start, end, held in chunks if end <= cut for k in held)
    if isinstance(got, VegetrackError):
        assert not expected, f"cut at {cut}: {got}"
        return
    frames, stats, info = got
    assert [k for k, _ in frames] == expected
    assert all(b == datas[k] for k, b in frames)
    if cut < len(data) - 1:  # a cut inside the last bytes may keep the data section whole
        assert info["damage"]["problems"] or len(expected) == FRAMES


@SETTINGS
@given(frac=st.floats(0.0, 1.0, exclude_max=True), mask=st.integers(1, 255))
def test_flipped_byte_loses_at_most_its_chunk(base, frac, mask):
    data, datas, chunks = base
    pos = int(frac * len(data))
    bad = bytearray(data)
    bad[pos] ^= mask
    got = _read(bytes(bad))
    if isinstance(got, VegetrackError):
        assert pos < 8, f"flip at {pos}: {got}"  # only a broken magic makes it not an MCAP
        return
    frames, stats, _info = got
    hit = next((held for start, end, held in chunks if start <= pos < end), set())
    indices = [k for k, _ in frames]
    assert indices == sorted(indices)
    assert set(range(FRAMES)) - set(indices) <= hit
    assert all(b == datas[k] for k, b in frames), "a frame came back with another frame's number or damaged bytes"
    assert stats.chunks_skipped <= 1


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    cut=st.floats(0.05, 1.0),
    flips=st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(1, 255)), max_size=4),
)
def test_several_faults_never_escape_the_api(base, cut, flips):
    data, datas, _chunks = base
    bad = bytearray(data[: int(cut * len(data))])
    for frac, mask in flips:
        if bad:
            bad[int(frac * len(bad))] ^= mask
    got = _read(bytes(bad))
    if not isinstance(got, VegetrackError):
        frames, _stats, _info = got
        assert len(frames) <= FRAMES


@SETTINGS
@given(frac=st.floats(0.0, 1.0, exclude_max=True), mask=st.integers(1, 255))
def test_flip_in_an_unindexed_file_loses_at_most_its_chunk(base, frac, mask):
    data, datas, chunks = base
    bad = bytearray(data[: chunks[-1][1]])  # no summary: the record-by-record walk, resyncing on damage
    pos = 8 + int(frac * (len(bad) - 8))
    bad[pos] ^= mask
    got = _read(bytes(bad))
    in_first = pos < chunks[0][1]  # the first chunk also holds the channel definitions
    if isinstance(got, VegetrackError):
        assert in_first, f"flip at {pos}: {got}"
        return
    frames, _stats, _info = got
    assert all(b == datas[k] for k, b in frames), "a frame came back with another frame's number"
    hit = next((held for start, end, held in chunks if start <= pos < end), set())
    assert set(range(FRAMES)) - {k for k, _ in frames} <= hit


def test_every_flip_of_the_records_between_two_chunks_loses_at_most_its_chunk(base):
    """Each byte from chunk 1's end (its message index) to 80 bytes into chunk 2 (its header), flipped by
    three masks, in a file without a summary. Found by the test above: a message index length grown past the
    next chunk, an inner length that makes the library read past the record, and a message index whose opcode
    reads as a message (it took a frame number)."""
    data, datas, chunks = base
    whole = data[: chunks[-1][1]]
    for pos in range(chunks[1][1], chunks[2][0] + 80):
        for mask in (1, 2, 128):
            bad = bytearray(whole)
            bad[pos] ^= mask
            got = _read(bytes(bad))
            assert not isinstance(got, VegetrackError), (pos, mask, got)
            frames, _stats, _info = got
            hit = chunks[2][2] if pos >= chunks[2][0] else set()
            assert set(range(FRAMES)) - {k for k, _ in frames} <= hit, (pos, mask)
            assert all(b == datas[k] for k, b in frames), (pos, mask)


def test_a_record_with_fields_this_reader_does_not_know_is_read_whole(base, tmp_path):
    """The spec lets records grow: a message index with 8 bytes more than its known fields (its length
    says so) in a file without a summary costs no frame and no damage warning."""
    data, datas, chunks = base
    whole = bytearray(data[: chunks[-1][1]])
    at = chunks[1][1]  # chunk 1's message index
    length = int.from_bytes(whole[at + 1 : at + 9], "little")
    whole[at + 1 : at + 9] = (length + 8).to_bytes(8, "little")
    whole[at + 9 + length : at + 9 + length] = b"\x00" * 8
    path = tmp_path / "grown.mcap"
    path.write_bytes(bytes(whole))
    warnings = Warnings(echo=False)
    d = open_drive(path, warnings)
    frames = [(f.index, f.data) for f in d.frames()]
    assert [k for k, _ in frames] == list(range(FRAMES))
    assert all(b == datas[k] for k, b in frames)
    assert "record_damaged" not in warnings.counts, warnings.messages
