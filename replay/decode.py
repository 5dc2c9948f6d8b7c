"""Decoded messages to records: images to BGR arrays, poses to planar odometry, spray events.

A message is whatever a reader's deserializer returns: an object with attributes (ROS 2 CDR via
mcap-ros2, rosbags dataclasses, protobuf) or a ``dict`` (JSON). Type names are canonical
``pkg/Type`` (``sensor_msgs/CompressedImage``) or ``foxglove.CompressedImage``; see :func:`canonical_type`.
Every failure raises :class:`DecodeError`; callers add file, topic and frame.
"""

from __future__ import annotations

import base64
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import simplejpeg

from replay.imagehead import Header, ImageDamage, media_type_of, read_header
from replay.limits import Limits
from tracking.errors import DecodeError

__all__ = [
    "DecodedImage",
    "EncodedFrame",
    "ImageDamage",
    "ImagePayload",
    "check_image",
    "checked_header",
    "damage_of",
    "decode_compressed",
    "decode_image",
    "decode_payload",
    "decode_raw",
    "image_payload",
    "media_type_of",
]
_LIMITS = Limits.from_env()

FILE_IMAGE = "image/file"  # an image file of a folder drive: the message is its bytes
IMAGE_TYPES = frozenset(
    {"sensor_msgs/CompressedImage", "sensor_msgs/Image", "foxglove.CompressedImage", "foxglove.RawImage", FILE_IMAGE}
)
ODOMETRY_TYPES = frozenset({"nav_msgs/Odometry", "geometry_msgs/PoseStamped", "geometry_msgs/TransformStamped"})
SPRAYER_TYPES = frozenset({"vegetrack_msgs/SprayEvent"})

# ROS bayer_* pattern -> OpenCV conversion (pattern named by the top-left 2x2 block).
_BAYER = {
    "rggb": cv2.COLOR_BayerRGGB2BGR,
    "bggr": cv2.COLOR_BayerBGGR2BGR,
    "gbrg": cv2.COLOR_BayerGBRG2BGR,
    "grbg": cv2.COLOR_BayerGRBG2BGR,
}
# encoding -> (channels, bytes per channel, conversion to BGR or None)
_RAW = {
    "bgr8": (3, 1, None),
    "8UC3": (3, 1, None),
    "rgb8": (3, 1, cv2.COLOR_RGB2BGR),
    "bgra8": (4, 1, cv2.COLOR_BGRA2BGR),
    "8UC4": (4, 1, cv2.COLOR_BGRA2BGR),
    "rgba8": (4, 1, cv2.COLOR_RGBA2BGR),
    "mono8": (1, 1, cv2.COLOR_GRAY2BGR),
    "8UC1": (1, 1, cv2.COLOR_GRAY2BGR),
    "mono16": (1, 2, cv2.COLOR_GRAY2BGR),
    "16UC1": (1, 2, cv2.COLOR_GRAY2BGR),
    "bgr16": (3, 2, None),
    "rgb16": (3, 2, cv2.COLOR_RGB2BGR),
    "uyvy": (2, 1, cv2.COLOR_YUV2BGR_UYVY),
    "yuv422": (2, 1, cv2.COLOR_YUV2BGR_UYVY),
    "yuyv": (2, 1, cv2.COLOR_YUV2BGR_YUYV),
    "yuv422_yuy2": (2, 1, cv2.COLOR_YUV2BGR_YUYV),
}


@dataclass(frozen=True, slots=True)
class DecodedImage:
    """A BGR uint8 image plus the compressed bytes it came from (if any)."""

    bgr: np.ndarray
    data: bytes | None = None
    media_type: str | None = None


def canonical_type(name: str) -> str:
    """``sensor_msgs/msg/Image`` and ``sensor_msgs/Image`` -> ``sensor_msgs/Image``."""
    return name.replace("/msg/", "/")


def topic_kind(msgtype: str) -> str:
    """One of "image", "odometry", "sprayer", "other" for a message type name."""
    t = canonical_type(msgtype)
    if t in IMAGE_TYPES:
        return "image"
    if t in ODOMETRY_TYPES:
        return "odometry"
    if t in SPRAYER_TYPES:
        return "sprayer"
    return "other"


def field(msg: Any, name: str) -> Any:
    """A field of a decoded message, whether it is an object or a JSON dict."""
    try:
        return msg[name] if isinstance(msg, dict) else getattr(msg, name)
    except (KeyError, AttributeError) as e:
        raise DecodeError(f"message has no field {name!r}") from e


def _bytes(value: Any) -> bytes:
    if isinstance(value, bytes):
        return value
    if isinstance(value, memoryview):
        return value.tobytes()
    if isinstance(value, str):  # JSON carries bytes as base64
        try:
            return base64.b64decode(value, validate=True)
        except ValueError as e:
            raise DecodeError(f"image data is not valid base64: {e}") from e
    if isinstance(value, np.ndarray):
        return value.astype(np.uint8, copy=False).tobytes()
    if isinstance(value, bytearray):
        return bytes(value)
    if isinstance(value, list):
        return bytes(value)
    raise DecodeError(f"image data has unexpected type {type(value).__name__}")


def checked_header(data: bytes, limits: Limits | None = None) -> Header:
    """The header of a compressed image whose claimed size the bytes present can back; else ImageDamage."""
    if not data:
        raise ImageDamage("compressed image is empty")
    head = read_header(data)
    allowed = (limits or _LIMITS).pixels_allowed(len(data))
    if head.width <= 0 or head.height <= 0 or head.width * head.height > allowed:
        raise ImageDamage(
            f"{head.media_type} header claims {head.width}x{head.height} pixels from {len(data)} bytes; "
            f"the limit for that is {allowed} pixels (VEGETRACK_MAX_PIXELS, VEGETRACK_MAX_RATIO)",
            "implausible_size",
        )
    return head


def decode_compressed(data: bytes, limits: Limits | None = None) -> DecodedImage:
    """JPEG/PNG/WebP bytes to BGR (16-bit PNGs are scaled to 8 bits, grey is expanded).

    The header's size is checked against ``limits`` before decoding; JPEGs are decoded strictly
    (libjpeg-turbo through simplejpeg: a warning such as "Corrupt JPEG data" or a missing EOI is an error),
    so damaged entropy data is :class:`ImageDamage` rather than a garbage frame.
    """
    head = checked_header(data, limits)
    if head.media_type == "image/jpeg" and head.colorspace not in ("CMYK", "YCCK"):
        try:
            img = simplejpeg.decode_jpeg(data, colorspace="BGR", strict=True)
        except ValueError as e:
            raise ImageDamage(f"corrupt JPEG data ({len(data)} bytes): {e}", "corrupt_jpeg") from e
        return DecodedImage(img, data, head.media_type)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ImageDamage(f"cannot decode {len(data)} bytes of {head.media_type} (starts {data[:4].hex()})")
    return DecodedImage(img, data, head.media_type)


def decode_raw(encoding: str, height: int, width: int, step: int, data: bytes, big_endian: bool = False) -> np.ndarray:
    """An uncompressed ROS/Foxglove image buffer to BGR uint8."""
    enc = encoding.strip()
    low = enc.lower()
    if height <= 0 or width <= 0:
        raise ImageDamage(f"image of size {width}x{height}", "implausible_size")
    if width * height > _LIMITS.max_pixels:
        why = f"image of {width}x{height} pixels is over the limit of {_LIMITS.max_pixels} (VEGETRACK_MAX_PIXELS)"
        raise ImageDamage(why, "implausible_size")
    if low.startswith("bayer_"):
        pattern, bits = low[6:10], low[10:]
        if pattern not in _BAYER or bits not in ("8", "16"):
            raise DecodeError(f"unsupported bayer encoding {encoding!r}")
        channels, depth, code = 1, int(bits) // 8, _BAYER[pattern]
    elif enc in _RAW or low in _RAW:
        channels, depth, conv = _RAW.get(enc) or _RAW[low]
        code = -1 if conv is None else conv
    else:
        raise DecodeError(f"unsupported image encoding {encoding!r}")
    row = width * channels * depth
    step = step or row
    if step < row or len(data) < step * (height - 1) + row:
        raise ImageDamage(
            f"{encoding} image {width}x{height} step {step} needs more than the {len(data)} bytes given",
            "implausible_size",
        )
    buf = np.frombuffer(data, np.uint8)
    if len(buf) < step * height:  # last row may lack its padding
        buf = np.concatenate([buf, np.zeros(step * height - len(buf), np.uint8)])
    rows = buf[: step * height].reshape(height, step)[:, :row]
    if depth == 2:
        dt = np.dtype(">u2" if big_endian else "<u2")
        wide: np.ndarray = np.ascontiguousarray(rows).view(dt).reshape(height, width, channels).astype(np.uint16)
        if low.startswith("bayer_"):
            bayer: np.ndarray = np.asarray(cv2.cvtColor(wide[:, :, 0], code), np.uint16)
            return (bayer >> 8).astype(np.uint8)
        px: np.ndarray = (wide >> 8).astype(np.uint8)
    else:
        px = np.ascontiguousarray(rows).reshape(height, width, channels)
    if channels == 1:
        px = px[:, :, 0]
    return px if code < 0 else cv2.cvtColor(px, code)


@dataclass(frozen=True, slots=True)
class ImagePayload:
    """What decoding an image message needs, as plain picklable values (a process pool's task): the compressed
    bytes, or a raw buffer with its layout (``raw`` = (encoding, height, width, step, big_endian))."""

    data: bytes
    raw: tuple[str, int, int, int, bool] | None = None


def image_payload(msg: Any, msgtype: str) -> ImagePayload:
    """The bytes (and raw layout) of any supported image message, without decoding: microseconds a frame."""
    t = canonical_type(msgtype)
    if t == FILE_IMAGE:
        return ImagePayload(_bytes(msg))
    if t in ("sensor_msgs/CompressedImage", "foxglove.CompressedImage"):
        return ImagePayload(_bytes(field(msg, "data")))
    if t in ("sensor_msgs/Image", "foxglove.RawImage"):
        layout = (
            str(field(msg, "encoding")),
            int(field(msg, "height")),
            int(field(msg, "width")),
            int(field(msg, "step")),
            t == "sensor_msgs/Image" and bool(field(msg, "is_bigendian")),  # foxglove has no such field
        )
        return ImagePayload(_bytes(field(msg, "data")), layout)
    raise DecodeError(f"{msgtype} is not an image type")


def decode_payload(payload: ImagePayload) -> DecodedImage:
    """An :class:`ImagePayload` to a :class:`DecodedImage` (the work of :func:`decode_image` after the fields)."""
    try:
        if payload.raw is None:
            return decode_compressed(payload.data)
        return DecodedImage(decode_raw(*payload.raw[:4], payload.data, payload.raw[4]))
    except cv2.error as e:
        raise DecodeError(f"OpenCV cannot convert the image: {e.err}") from e


@dataclass(frozen=True, slots=True)
class EncodedFrame:
    """A selected image message before decoding: where it is in the drive and its picklable payload."""

    index: int
    t_ns: int
    topic: str
    source: str
    offset: int | None
    payload: ImagePayload


def damage_of(e: BaseException) -> tuple[str, str]:
    """(why, reason) of a frame that would not decode: the warning's text and the summary's count."""
    why = str(e) if isinstance(e, DecodeError) else f"{type(e).__name__}: {e}"
    return why, getattr(e, "reason", "undecodable_image")


def decode_image(msg: Any, msgtype: str) -> DecodedImage:
    """Any supported image message to a :class:`DecodedImage`."""
    return decode_payload(image_payload(msg, msgtype))


def check_image(msg: Any, msgtype: str) -> None:
    """What :func:`decode_image` checks before decoding (sizes against the bytes present), without decoding:
    microseconds a frame. Raises :class:`ImageDamage` (or DecodeError) where decode_image would."""
    t = canonical_type(msgtype)
    if t == FILE_IMAGE:
        checked_header(_bytes(msg))
    elif t in ("sensor_msgs/CompressedImage", "foxglove.CompressedImage"):
        checked_header(_bytes(field(msg, "data")))
    elif t in ("sensor_msgs/Image", "foxglove.RawImage"):
        h, w, step = int(field(msg, "height")), int(field(msg, "width")), int(field(msg, "step"))
        n = len(field(msg, "data"))
        if h <= 0 or w <= 0 or w * h > _LIMITS.max_pixels or step * (h - 1) + w > n:
            raise ImageDamage(f"raw image {w}x{h} step {step} does not fit its {n} bytes", "implausible_size")
    else:
        raise DecodeError(f"{msgtype} is not an image type")


def yaw_of(q: Any) -> float:
    """Yaw (rotation about z) of a quaternion with fields x, y, z, w."""
    x, y, z, w = (float(field(q, k)) for k in ("x", "y", "z", "w"))
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def planar_pose(msg: Any, msgtype: str) -> tuple[float, float, float]:
    """(x, y, yaw) of an Odometry, PoseStamped or TransformStamped message."""
    t = canonical_type(msgtype)
    if t == "nav_msgs/Odometry":
        pose = field(field(msg, "pose"), "pose")
        pos, rot = field(pose, "position"), field(pose, "orientation")
    elif t == "geometry_msgs/PoseStamped":
        pose = field(msg, "pose")
        pos, rot = field(pose, "position"), field(pose, "orientation")
    elif t == "geometry_msgs/TransformStamped":
        tf = field(msg, "transform")
        pos, rot = field(tf, "translation"), field(tf, "rotation")
    else:
        raise DecodeError(f"{msgtype} is not an odometry type")
    return float(field(pos, "x")), float(field(pos, "y")), yaw_of(rot)


def spray_fields(msg: Any) -> tuple[int, float]:
    """(nozzle, dose_ml) of a vegetrack_msgs/SprayEvent."""
    return int(field(msg, "nozzle")), float(field(msg, "dose_ml"))
