"""Image encodings, poses and kinds in replay.decode, on tiny hand-made buffers."""

from __future__ import annotations

import base64
import math

import cv2
import numpy as np
import pytest

from replay import decode
from tracking.errors import DecodeError

H, W = 6, 8


def _bgr() -> np.ndarray:
    rng = np.random.default_rng(3)
    return rng.integers(0, 256, (H, W, 3), dtype=np.uint8)


def _raw(encoding: str, data: bytes, step: int, big: bool = False, h: int = H, w: int = W) -> np.ndarray:
    msg = {"encoding": encoding, "height": h, "width": w, "step": step, "data": data, "is_bigendian": int(big)}
    return decode.decode_image(msg, "sensor_msgs/msg/Image").bgr


@pytest.mark.parametrize(
    ("encoding", "make"),
    [
        ("bgr8", lambda b: b),
        ("rgb8", lambda b: b[:, :, ::-1]),
        ("bgra8", lambda b: np.dstack([b, np.full((H, W), 255, np.uint8)])),
        ("rgba8", lambda b: np.dstack([b[:, :, ::-1], np.full((H, W), 7, np.uint8)])),
    ],
)
def test_colour_encodings(encoding, make):
    bgr = _bgr()
    px = np.ascontiguousarray(make(bgr))
    assert np.array_equal(_raw(encoding, px.tobytes(), px.shape[1] * px.shape[2]), bgr)


def test_row_padding_is_dropped():
    bgr = _bgr()
    padded = np.zeros((H, W * 3 + 5), np.uint8)
    padded[:, : W * 3] = bgr.reshape(H, -1)
    assert np.array_equal(_raw("bgr8", padded.tobytes(), W * 3 + 5), bgr)


def test_mono8_and_mono16_both_endians():
    grey = _bgr()[:, :, 0]
    out = _raw("mono8", grey.tobytes(), W)
    assert out.shape == (H, W, 3) and np.array_equal(out[:, :, 1], grey)
    wide = grey.astype(np.uint16) * 256 + 17
    for big in (False, True):
        data = wide.astype(">u2" if big else "<u2").tobytes()
        assert np.array_equal(_raw("mono16", data, W * 2, big)[:, :, 2], grey)


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_patterns_give_the_right_colour(pattern):
    b, g, r = 30, 100, 200
    val = {"r": r, "g": g, "b": b}
    mosaic = np.zeros((8, 8), np.uint8)
    for i, ch in enumerate(pattern):
        mosaic[i // 2 :: 2, i % 2 :: 2] = val[ch]
    out = _raw(f"bayer_{pattern}8", mosaic.tobytes(), 8, h=8, w=8)
    assert tuple(int(v) for v in out[4, 4]) == (b, g, r)
    out16 = _raw(f"bayer_{pattern}16", (mosaic.astype("<u2") * 256).tobytes(), 16, h=8, w=8)
    assert tuple(int(v) for v in out16[4, 4]) == (b, g, r)


def test_compressed_jpeg_png_and_json_base64():
    bgr = _bgr()
    ok, png = cv2.imencode(".png", bgr)
    got = decode.decode_image({"format": "png", "data": png.tobytes()}, "sensor_msgs/msg/CompressedImage")
    assert np.array_equal(got.bgr, bgr) and got.media_type == "image/png" and got.data == png.tobytes()
    b64 = base64.b64encode(png.tobytes()).decode()
    got = decode.decode_image({"format": "png", "data": b64}, "foxglove.CompressedImage")
    assert np.array_equal(got.bgr, bgr)
    ok, jpg = cv2.imencode(".jpg", bgr)
    got = decode.decode_image({"format": "jpeg", "data": jpg.tobytes()}, "sensor_msgs/CompressedImage")
    assert got.media_type == "image/jpeg" and got.bgr.shape == (H, W, 3)


def test_foxglove_raw_image():
    bgr = _bgr()
    msg = {"encoding": "rgb8", "height": H, "width": W, "step": W * 3, "data": bgr[:, :, ::-1].tobytes()}
    assert np.array_equal(decode.decode_image(msg, "foxglove.RawImage").bgr, bgr)


def test_bad_images_raise_decode_error():
    with pytest.raises(DecodeError, match="not a JPEG, PNG or WebP"):
        decode.decode_image({"data": b"\x00\x01\x02"}, "sensor_msgs/msg/CompressedImage")
    with pytest.raises(DecodeError, match="empty"):
        decode.decode_image({"data": b""}, "sensor_msgs/msg/CompressedImage")
    with pytest.raises(DecodeError, match="unsupported image encoding"):
        _raw("32FC7", b"\x00" * 100, 8)
    with pytest.raises(DecodeError, match="needs more"):
        _raw("bgr8", b"\x00" * 10, W * 3)
    with pytest.raises(DecodeError, match="no field"):
        decode.decode_image({"height": 1}, "sensor_msgs/msg/Image")


def test_planar_poses_and_kinds():
    q = {"x": 0.0, "y": 0.0, "z": math.sin(0.3), "w": math.cos(0.3)}
    odom = {"pose": {"pose": {"position": {"x": 1.5, "y": -2.0, "z": 0.0}, "orientation": q}}}
    assert decode.planar_pose(odom, "nav_msgs/msg/Odometry") == pytest.approx((1.5, -2.0, 0.6))
    ps = {"pose": {"position": {"x": 1.0, "y": 2.0, "z": 0.0}, "orientation": q}}
    assert decode.planar_pose(ps, "geometry_msgs/PoseStamped") == pytest.approx((1.0, 2.0, 0.6))
    tf = {"transform": {"translation": {"x": 3.0, "y": 4.0, "z": 0.0}, "rotation": q}}
    assert decode.planar_pose(tf, "geometry_msgs/msg/TransformStamped") == pytest.approx((3.0, 4.0, 0.6))
    assert decode.topic_kind("sensor_msgs/msg/Image") == "image"
    assert decode.topic_kind("foxglove.RawImage") == "image"
    assert decode.topic_kind("vegetrack_msgs/msg/SprayEvent") == "sprayer"
    assert decode.topic_kind("std_msgs/msg/String") == "other"


@pytest.mark.parametrize("frame_id", ["", "c", "cam", "camera_down_optical"])
@pytest.mark.parametrize("fmt", ["", "jpeg", "rgb8; jpeg compressed bgr8"])
def test_compressed_image_fast_paths_match_the_generic_decoders(frame_id, fmt):
    from rosbags.typesys import Stores, get_typestore

    from replay.readers.deserialize import compressed_image_cdr, compressed_image_ros1, rosbags_cdr, rosbags_ros1

    name = "sensor_msgs/msg/CompressedImage"
    for store_id, fast, generic, ser in (
        (Stores.ROS2_HUMBLE, compressed_image_cdr, rosbags_cdr(name), "serialize_cdr"),
        (Stores.ROS1_NOETIC, compressed_image_ros1, rosbags_ros1(name, ""), "serialize_ros1"),
    ):
        store = get_typestore(store_id)
        t = store.types
        hdr_kw = {"seq": 3} if store_id == Stores.ROS1_NOETIC else {}
        hdr = t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=5, nanosec=7), frame_id=frame_id, **hdr_kw
        )
        payload = np.arange(13, dtype=np.uint8)
        raw = bytes(getattr(store, ser)(t[name](header=hdr, format=fmt, data=payload), name))
        got = fast(raw)
        ref = generic(raw)
        assert got["format"] == ref.format == fmt and bytes(got["data"]) == ref.data.tobytes() == payload.tobytes()
        with pytest.raises(DecodeError):
            fast(raw[: len(raw) - 5])


def test_yuv422_and_ros2idl_schemas():
    grey = np.full((2, 4), 128, np.uint8)
    uyvy = np.stack([grey, grey], axis=-1)  # U=V=128, Y=128: mid grey
    out = _raw("yuv422", uyvy.tobytes(), 8, h=2, w=4)
    assert out.shape == (2, 4, 3) and np.all(np.abs(out.astype(int) - 128) <= 2)

    from rosbags.typesys import Stores, get_types_from_idl, get_typestore

    from replay.readers.deserialize import make_deserializer

    idl = "module pkg { module msg { struct Pt { double x; double y; }; }; };\n"
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_idl(idl))
    raw = bytes(store.serialize_cdr(store.types["pkg/msg/Pt"](x=1.5, y=-2.0), "pkg/msg/Pt"))
    msg = make_deserializer("cdr", "pkg/msg/Pt", "ros2idl", idl.encode(), where="t")(memoryview(raw))
    assert (msg.x, msg.y) == (1.5, -2.0)
    with pytest.raises(DecodeError, match="cannot parse schema"):
        make_deserializer("cdr", "pkg/msg/Pt", "ros2idl", b"module {", where="t")
