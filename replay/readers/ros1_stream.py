"""Messages of an opened ``rosbags.rosbag1.Reader``, walked chunk by chunk without a copy per message.

rosbags seeks every message through its index and copies it out of a fresh chunk buffer; for camera
frames that is two fresh 300 kB allocations per frame. Here each chunk is read once into a reused
buffer (uncompressed chunks) and its records are walked in file order; payloads are views into it,
valid until the next message is asked for. Chunks are merged on their start times (chunk info), so
messages come out in time order.
"""

from __future__ import annotations

import heapq
import struct
from collections.abc import Collection, Iterator
from typing import Any

from replay.readers.chunkbuf import ChunkBuffers

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")
_MSGDATA = 2


def _fields(buf: memoryview, start: int, end: int) -> dict[bytes, memoryview]:
    out = {}
    pos = start
    while pos + 4 <= end:
        (n,) = _U32.unpack_from(buf, pos)
        field = buf[pos + 4 : pos + 4 + n]
        if pos + 4 + n > end:
            raise ValueError("record header field runs past the header")
        eq = bytes(field[:32]).find(b"=")
        if eq < 0:
            raise ValueError("record header field without '='")
        out[bytes(field[:eq])] = field[eq + 1 :]
        pos += 4 + n
    return out


def _records(buf: memoryview, conns: Collection[int]) -> Iterator[tuple[int, int, memoryview]]:
    """(time ns, connection, payload view) of the chunk's message records on ``conns``."""
    pos, n = 0, len(buf)
    while pos + 4 <= n:
        (hlen,) = _U32.unpack_from(buf, pos)
        hend = pos + 4 + hlen
        if hend + 4 > n:
            raise ValueError(f"record at {pos} in the chunk runs past it")
        fields = _fields(buf, pos + 4, hend)
        (dlen,) = _U32.unpack_from(buf, hend)
        dend = hend + 4 + dlen
        if dend > n:
            raise ValueError(f"record data at {hend} in the chunk runs past it")
        op = fields.get(b"op")
        if op is not None and len(op) == 1 and op[0] == _MSGDATA:
            (conn,) = _U32.unpack(fields[b"conn"])
            if conn in conns:
                sec, nsec = _TIME.unpack(fields[b"time"])
                yield sec * 1_000_000_000 + nsec, conn, buf[hend + 4 : dend]
        pos = dend


def ros1_messages(reader: Any, conns: Collection[int]) -> Iterator[tuple[int, int, memoryview | bytes]]:
    """(connection id, time ns, payload) of ``conns`` in time order, from an open rosbag1 reader."""
    from rosbags.rosbag1.reader import Compression, decompressors

    plain = decompressors[Compression.NONE.value]
    infos = sorted(reader.chunk_infos, key=lambda c: c.pos)
    heap: list[tuple[int, int, int, memoryview | bytes]] = []
    seq = 0
    bufs = ChunkBuffers()
    fh = reader.bio
    for info in infos:
        if not set(info.connection_counts) & set(conns):
            continue
        while heap and heap[0][0] < info.start_time:
            t, _, conn, data = heapq.heappop(heap)
            yield conn, t, data
        for i, e in enumerate(heap):  # still waiting: copy out before the buffer is reused
            if isinstance(e[3], memoryview):
                heap[i] = (*e[:3], e[3].tobytes())
        chunk = reader.chunks[info.pos]
        fh.seek(chunk.datapos)
        if chunk.decompressor is plain:
            raw = bufs.read(fh, chunk.datasize)
            if raw is None:
                raise ValueError(f"chunk at {info.pos} runs past the end of the file")
        else:
            raw = memoryview(chunk.decompressor(fh.read(chunk.datasize)))
        for t, conn, data in _records(raw, conns):
            heapq.heappush(heap, (t, seq, conn, data))
            seq += 1
    while heap:
        t, _, conn, data = heapq.heappop(heap)
        yield conn, t, data
