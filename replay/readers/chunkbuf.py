"""A reusable buffer for decompressing MCAP chunks.

A fresh megabyte-sized ``bytes`` per chunk costs a page fault per 4 kB on first touch: measured here,
``lz4.frame.decompress`` of a 1.3 MB chunk of JPEGs took ~0.4 ms per frame against ~0.04 ms when
decompressing into memory that is reused. So one pass keeps one buffer for the decompressed contents
and overwrites it chunk after chunk. Views into it are valid until the next chunk is decompressed; the
MCAP pass copies whatever it still holds before that.

The chunk's uncompressed size is a claim: it is checked against :class:`replay.limits.Limits` (a ratio to
the compressed bytes present) before anything is allocated, and the buffer is ``numpy.empty`` memory,
so pages become resident only as decompressed bytes are actually written into them.
"""

from __future__ import annotations

import struct

import numpy as np

from replay.limits import ClaimError, Limits

_LZ4_MAGIC = 0x184D2204
_LZ4_BLOCK_MAX = {4: 1 << 16, 5: 1 << 18, 6: 1 << 20, 7: 1 << 22}
_U32 = struct.Struct("<I")


def _grown(buf: np.ndarray, n: int, cap: int) -> np.ndarray:
    """``buf`` if it holds ``n`` bytes, else a new, larger one (never resized: views may still exist)."""
    return buf if len(buf) >= n else np.empty(min(cap, max(n + n // 4, 2 * len(buf))), np.uint8)


def lz4_frame_into(src: memoryview, out: memoryview) -> int:
    """Decompress one LZ4 frame into ``out``; returns the number of bytes written."""
    import lz4.block

    if len(src) < 7 or _U32.unpack_from(src, 0)[0] != _LZ4_MAGIC:
        raise ValueError("not an LZ4 frame")
    flg, bd = src[4], src[5]
    if flg >> 6 != 1:
        raise ValueError(f"LZ4 frame version {flg >> 6} is not supported")
    linked, block_sum = not flg & 0x20, bool(flg & 0x10)
    pos = 6 + (8 if flg & 0x08 else 0) + (4 if flg & 0x01 else 0) + 1
    block_max = _LZ4_BLOCK_MAX.get((bd >> 4) & 7)
    if block_max is None:
        raise ValueError("LZ4 frame with an invalid block size")
    n = 0
    while True:
        (size,) = _U32.unpack_from(src, pos)
        pos += 4
        if size == 0:
            return n
        stored, size = size & 0x80000000, size & 0x7FFFFFFF
        if pos + size > len(src):
            raise ValueError("LZ4 block runs past the chunk")
        block = src[pos : pos + size]
        pos += size + (4 if block_sum else 0)
        if stored:
            piece: bytes | memoryview = block
        else:
            prefix = bytes(out[max(0, n - 65536) : n]) if linked and n else None
            piece = lz4.block.decompress(block, uncompressed_size=block_max, dict=prefix)
        if n + len(piece) > len(out):
            raise ValueError("LZ4 frame decompresses to more than the chunk's uncompressed size")
        out[n : n + len(piece)] = piece
        n += len(piece)


def zstd_into(src: memoryview, out: memoryview) -> int:
    import zstandard

    reader = zstandard.ZstdDecompressor().stream_reader(src)
    n = 0
    while n < len(out):
        k = reader.readinto(out[n:])
        if k == 0:
            break
        n += k
    return n


class ChunkBuffers:
    """The decompression buffer of one pass."""

    def __init__(self, limits: Limits | None = None) -> None:
        self.limits = limits or Limits()
        self._raw = np.empty(0, np.uint8)

    def decompress(self, compression: str, data: memoryview, size: int) -> memoryview:
        """The chunk's records: ``data`` itself when stored uncompressed. Raises :class:`ClaimError` when
        ``size`` is more than the compressed bytes may stand for."""
        if compression == "":
            return data
        allowed = self.limits.chunk_allowed(len(data))
        if size > allowed:
            raise ClaimError(
                f"claims {size} bytes uncompressed from {len(data)} compressed; the limit for that is {allowed} "
                "(VEGETRACK_MAX_CHUNK_MB, VEGETRACK_MAX_RATIO)"
            )
        self._raw = _grown(self._raw, size, allowed)
        out = self._raw.data[:size]
        if compression == "lz4":
            n = lz4_frame_into(data, out)
        elif compression == "zstd":
            n = zstd_into(data, out)
        else:
            raise ValueError(f"unknown chunk compression {compression!r}")
        if n != size:
            raise ValueError(f"chunk decompresses to {n} bytes, its header says {size}")
        return out
