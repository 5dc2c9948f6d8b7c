"""What a compressed image claims to be, read from its header without decoding it (microseconds).

JPEG through libjpeg-turbo's header parser (``simplejpeg.decode_jpeg_header``), PNG from ``IHDR``, WebP
from its ``VP8``/``VP8L``/``VP8X`` chunk. The decoder is only called once the claimed size has passed
:meth:`replay.limits.Limits.pixels_allowed`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import simplejpeg

from tracking.errors import DecodeError


class ImageDamage(DecodeError):
    """A compressed image that is damage: ``reason`` is the count it goes under in the summary."""

    def __init__(self, message: str, reason: str = "undecodable_image") -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Header:
    media_type: str  # "image/jpeg", "image/png", "image/webp"
    width: int
    height: int
    colorspace: str = ""  # JPEG only: "YCbCr", "Gray", "CMYK", "YCCK" ...


def media_type_of(data: bytes | memoryview) -> str | None:
    head = bytes(data[:12])
    if head[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    if head[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "image/webp"
    return None


def _webp_size(data: bytes) -> tuple[int, int]:
    kind = data[12:16]
    if kind == b"VP8X" and len(data) >= 30:
        return 1 + int.from_bytes(data[24:27], "little"), 1 + int.from_bytes(data[27:30], "little")
    if kind == b"VP8L" and len(data) >= 25 and data[20] == 0x2F:
        bits = int.from_bytes(data[21:25], "little")
        return 1 + (bits & 0x3FFF), 1 + ((bits >> 14) & 0x3FFF)
    if kind == b"VP8 " and len(data) >= 30 and data[23:26] == b"\x9d\x01\x2a":
        w, h = struct.unpack_from("<HH", data, 26)
        return w & 0x3FFF, h & 0x3FFF
    raise ImageDamage("WebP header is cut short or unknown")


def read_header(data: bytes) -> Header:
    """The format and claimed size of a compressed image; :class:`ImageDamage` when it has none."""
    kind = media_type_of(data)
    if kind == "image/jpeg":
        try:
            h, w, colorspace, _sub = simplejpeg.decode_jpeg_header(data)
        except ValueError as e:
            raise ImageDamage(f"JPEG header unreadable: {e}", "corrupt_jpeg") from e
        return Header(kind, int(w), int(h), str(colorspace))
    if kind == "image/png":
        if len(data) < 24 or data[12:16] != b"IHDR":
            raise ImageDamage("PNG without an IHDR header")
        w, h = struct.unpack_from(">II", data, 16)
        return Header(kind, w, h)
    if kind == "image/webp":
        w, h = _webp_size(data)
        return Header(kind, w, h)
    raise ImageDamage(f"not a JPEG, PNG or WebP image ({len(data)} bytes, starts {bytes(data[:4]).hex()})")
