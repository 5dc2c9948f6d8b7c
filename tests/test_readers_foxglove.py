"""Foxglove image schemas in MCAP: protobuf (CompressedImage, RawImage) and JSON."""

from __future__ import annotations

import base64
import json

import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.writer import Writer as ProtoWriter
from readers_helpers import frame_image, jpeg

from replay.drive import open_drive
from tracking.errors import Warnings

T0 = 1_600_000_000_000_000_000


def test_foxglove_protobuf_compressed_and_raw_images(tmp_path):
    path = tmp_path / "fox.mcap"
    datas = []
    with open(path, "wb") as fh, ProtoWriter(fh, compression=CompressionType.LZ4) as w:
        for k in range(8):
            t = T0 + k * 50_000_000
            data = jpeg(frame_image(k))
            datas.append(data)
            msg = CompressedImage(frame_id="cam", data=data, format="jpeg")
            msg.timestamp.FromNanoseconds(t)
            w.write_message("/cam/compressed", msg, log_time=t, publish_time=t)
            img = frame_image(k)
            raw = RawImage(frame_id="cam", width=img.shape[1], height=img.shape[0], encoding="bgr8")
            raw.step, raw.data = img.shape[1] * 3, img.tobytes()
            w.write_message("/cam/raw", raw, log_time=t, publish_time=t)
    d = open_drive(path, Warnings(echo=False))
    kinds = {t.name: (t.msgtype, t.encoding, t.kind) for t in d.topics()}
    assert kinds["/cam/compressed"] == ("foxglove.CompressedImage", "protobuf", "image")
    assert kinds["/cam/raw"] == ("foxglove.RawImage", "protobuf", "image")
    frames = list(d.frames("/cam/compressed"))
    assert [f.data for f in frames] == datas and [f.t_ns for f in frames] == [T0 + k * 50_000_000 for k in range(8)]
    raws = list(d.frames("/cam/raw"))
    assert all(np.array_equal(f.image, frame_image(f.index)) for f in raws) and len(raws) == 8


def test_foxglove_json_compressed_image(tmp_path):
    path = tmp_path / "fox_json.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh, compression=CompressionType.NONE)
        w.start(profile="", library="test")
        sid = w.register_schema("foxglove.CompressedImage", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/cam/json", "json", sid)
        for k in range(3):
            t = T0 + k
            msg = {"timestamp": {"sec": 0, "nsec": k}, "frame_id": "c", "format": "jpeg"}
            msg["data"] = base64.b64encode(jpeg(frame_image(k))).decode()
            w.add_message(cid, log_time=t, data=json.dumps(msg).encode(), publish_time=t)
        w.finish()
    frames = list(open_drive(path, Warnings(echo=False)).frames())
    assert [f.index for f in frames] == [0, 1, 2] and frames[0].media_type == "image/jpeg"
