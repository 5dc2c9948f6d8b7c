"""How much memory a claim in a file may make the readers allocate.

Sizes written in a file (a chunk's uncompressed size, an image header's width and height, a mask's
``h w`` in ``gt.txt``) are claims. A reader checks each against the bytes actually present before it
allocates anything: a compressed byte may stand for at most ``ratio`` decoded bytes (or pixels), above a
``floor`` that every honest small input fits in, and nothing exceeds ``max_pixels`` / ``max_chunk``. What
fails the check is damage (counted and skipped), never an allocation.

Defaults suit the LettuceMOTS camera (810x1080) with room to spare; ``VEGETRACK_MAX_PIXELS``,
``VEGETRACK_MAX_CHUNK_MB`` and ``VEGETRACK_MAX_RATIO`` raise them for unusual drives. (A TOML config is
capped at 1 MiB in ``tracking.overlay``.)
"""

from __future__ import annotations

import os
from dataclasses import dataclass


def _env_int(name: str, default: int) -> int:
    text = os.environ.get(name, "").strip()
    return int(text) if text.isdigit() and int(text) > 0 else default


@dataclass(frozen=True, slots=True)
class Limits:
    """The ceilings of one reader; all in bytes or pixels."""

    max_pixels: int = 100_000_000  # an image or a mask frame: width x height
    floor_pixels: int = 4_000_000  # pixels any compressed image may claim, whatever its size
    pixels_per_byte: int = 1024  # above the floor: decoded pixels per compressed byte (flat PNGs ~350)
    max_chunk: int = 1 << 30  # a chunk's uncompressed size
    floor_chunk: int = 16 << 20  # bytes any chunk may decompress to, whatever its compressed size
    chunk_ratio: int = 1024  # above the floor: uncompressed bytes per compressed byte
    floor_mask_pixels: int = 32_000_000  # pixels the masks of any gt.txt may cover (columns they span)

    @classmethod
    def from_env(cls) -> Limits:
        """The defaults, with ``VEGETRACK_MAX_PIXELS``, ``VEGETRACK_MAX_CHUNK_MB``, ``VEGETRACK_MAX_RATIO``."""
        d = cls()
        ratio = _env_int("VEGETRACK_MAX_RATIO", d.pixels_per_byte)
        return cls(
            max_pixels=_env_int("VEGETRACK_MAX_PIXELS", d.max_pixels),
            pixels_per_byte=ratio,
            chunk_ratio=ratio,
            max_chunk=_env_int("VEGETRACK_MAX_CHUNK_MB", d.max_chunk >> 20) << 20,
        )

    def pixels_allowed(self, compressed_bytes: int) -> int:
        """The most pixels an image of ``compressed_bytes`` may decode to."""
        return min(self.max_pixels, max(self.floor_pixels, self.pixels_per_byte * compressed_bytes))

    def mask_pixels_allowed(self, file_bytes: int) -> int:
        """The most pixels the masks of a KITTI MOTS file of ``file_bytes`` may cover (their column spans)."""
        return max(self.floor_mask_pixels, self.pixels_per_byte * file_bytes)

    def chunk_allowed(self, compressed_bytes: int) -> int:
        """The most bytes a chunk of ``compressed_bytes`` may decompress to."""
        return min(self.max_chunk, max(self.floor_chunk, self.chunk_ratio * compressed_bytes))


class ClaimError(ValueError):
    """A size claimed by a file that the bytes present cannot back: damage, not an allocation."""
