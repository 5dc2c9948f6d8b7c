"""Payload bytes to message objects, per channel, by message and schema encoding.

A deserializer is built once per topic, and only for the topics actually read: a schema nobody can
parse on some other topic never stops the image topic. Build failures raise :class:`DecodeError`.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from typing import Any

from tracking.errors import DecodeError

SPRAY_EVENT_MSG = "builtin_interfaces/Time stamp\nint32 nozzle\nfloat64 dose_ml\n"
SPRAY_EVENT_MSG_ROS1 = "time stamp\nint32 nozzle\nfloat64 dose_ml\n"
SPRAY_EVENT = "vegetrack_msgs/msg/SprayEvent"


def _ros2_typestore(name: str, encoding: str, text: str) -> Any:
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    if text and encoding == "ros2idl":
        sep = "=" * 80 + "\n"
        parts = text.split(sep)[1:] if text.startswith(sep + "IDL: ") else [text]
        typs = {}
        for part in parts:
            idl = part.split("\n", 1)[1] if part.startswith("IDL: ") else part
            typs.update(get_types_from_idl(idl))
        store.register(typs)
    elif text:
        store.register(get_types_from_msg(text, name))
    elif name.replace("/msg/", "/") == "vegetrack_msgs/SprayEvent":
        store.register(get_types_from_msg(SPRAY_EVENT_MSG, SPRAY_EVENT))
    return store


COMPRESSED_IMAGE_TYPES = frozenset({"sensor_msgs/msg/CompressedImage", "sensor_msgs/CompressedImage"})
_U32 = struct.Struct("<I")


def _string_end(buf: memoryview, pos: int, what: str) -> int:
    if pos + 4 > len(buf):
        raise DecodeError(f"CompressedImage ends before its {what}")
    end = pos + 4 + _U32.unpack_from(buf, pos)[0]
    if end > len(buf):
        raise DecodeError(f"CompressedImage {what} runs {end - len(buf)} bytes past the message")
    return end


def compressed_image_cdr(data: bytes | memoryview) -> dict[str, Any]:
    """sensor_msgs/msg/CompressedImage from little-endian CDR without copying the image bytes.

    The hot path of every replay: mcap-ros2's generic decoder costs ~10x more per frame. Layout after
    the 4-byte encapsulation header: stamp (int32, uint32), frame_id, format (strings: uint32 length with
    the NUL, 4-aligned), data (uint32 count + bytes, 4-aligned).
    """
    buf = memoryview(data)
    if len(buf) < 16 or buf[1] != 1:  # 0x0001 = CDR little-endian
        raise DecodeError(f"not a little-endian CDR CompressedImage (header {bytes(buf[:4]).hex()})")
    body = buf[4:]
    pos = _string_end(body, 8, "frame_id")
    pos = (pos + 3) & ~3
    fmt_end = _string_end(body, pos, "format")
    fmt = str(body[pos + 4 : max(pos + 4, fmt_end - 1)], "utf-8", "replace")
    pos = (fmt_end + 3) & ~3
    end = _string_end(body, pos, "data")
    return {"format": fmt, "data": body[pos + 4 : end]}


def compressed_image_ros1(data: bytes | memoryview) -> dict[str, Any]:
    """sensor_msgs/CompressedImage from ROS 1 serialization (seq, stamp, frame_id, format, data; no padding)."""
    buf = memoryview(data)
    pos = _string_end(buf, 12, "frame_id")
    fmt_end = _string_end(buf, pos, "format")
    fmt = str(buf[pos + 4 : fmt_end], "utf-8", "replace")
    end = _string_end(buf, fmt_end, "data")
    return {"format": fmt, "data": buf[fmt_end + 4 : end]}


def rosbags_cdr(name: str, encoding: str = "", text: str = "") -> Callable[[bytes], Any]:
    """CDR via rosbags' type store (IDL schemas, bags without embedded definitions)."""
    store = _ros2_typestore(name, encoding, text)
    typename = name if "/msg/" in name else name.replace("/", "/msg/", 1)
    store.get_msgdef(typename)  # fails now, not per message, for unknown types
    return lambda data: store.deserialize_cdr(data, typename)


def rosbags_ros1(name: str, text: str) -> Callable[[bytes], Any]:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    typename = name if "/msg/" in name else name.replace("/", "/msg/", 1)
    if text:
        store.register(get_types_from_msg(text, typename))
    elif name.replace("/msg/", "/") == "vegetrack_msgs/SprayEvent":
        store.register(get_types_from_msg(SPRAY_EVENT_MSG_ROS1, SPRAY_EVENT))
    store.get_msgdef(typename)
    return lambda data: store.deserialize_ros1(data, typename)


def _mcap_ros2(name: str, data: bytes) -> Callable[[bytes], Any]:
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    fn = DecoderFactory().decoder_for("cdr", Schema(id=1, name=name, encoding="ros2msg", data=data))
    if fn is None:
        raise ValueError("no decoder")
    return fn


def _protobuf(name: str, data: bytes) -> Callable[[bytes], Any]:
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory

    fn = DecoderFactory().decoder_for("protobuf", Schema(id=1, name=name, encoding="protobuf", data=data))
    if fn is None:
        raise ValueError("no decoder")
    return fn


def _as_bytes(fn: Callable[[bytes], Any]) -> Callable[[bytes | memoryview], Any]:
    return lambda data: fn(data if isinstance(data, bytes) else bytes(data))


def make_deserializer(
    message_encoding: str, schema_name: str, schema_encoding: str, schema_data: bytes, where: str
) -> Callable[[bytes | memoryview], Any]:
    """A decoder for one channel; ``where`` names the file and topic in errors."""
    if message_encoding in ("cdr", "ros1") and schema_name in COMPRESSED_IMAGE_TYPES:
        return compressed_image_cdr if message_encoding == "cdr" else compressed_image_ros1
    return _as_bytes(_generic(message_encoding, schema_name, schema_encoding, schema_data, where))


def _generic(
    message_encoding: str, schema_name: str, schema_encoding: str, schema_data: bytes, where: str
) -> Callable[[bytes], Any]:
    try:
        if message_encoding == "cdr":
            if schema_encoding == "ros2msg" and schema_data:
                try:
                    return _mcap_ros2(schema_name, schema_data)
                except Exception:  # mcap-ros2 fails on some valid schemas; rosbags parses more
                    return rosbags_cdr(schema_name, "ros2msg", schema_data.decode())
            return rosbags_cdr(schema_name, schema_encoding, schema_data.decode())
        if message_encoding == "protobuf":
            return _protobuf(schema_name, schema_data)
        if message_encoding == "json":
            return json.loads
        if message_encoding == "ros1":
            return rosbags_ros1(schema_name, schema_data.decode())
    except Exception as e:  # parsers of the three libraries raise assorted types on bad schemas
        raise DecodeError(
            f"{where}: cannot parse schema {schema_name!r} ({schema_encoding or 'no schema'}): {type(e).__name__}: {e}"
        ) from e
    raise DecodeError(f"{where}: message encoding {message_encoding!r} cannot be decoded")
