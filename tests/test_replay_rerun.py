"""pass.rrd from hand-made TrackedFrames, read back with rr.chunk.RrdReader."""

from __future__ import annotations

import numpy as np
import rerun as rr

from replay.geometry import SprayConfig
from replay.sinks.rerun_sink import RerunSink
from replay.stages.spray import SprayStage
from tests.replay_fakes import PLANTS, out_and_back, pass_frames


def read_rrd(path):
    chunks = rr.chunk.RrdReader(path).stream().to_chunks()
    by_entity: dict[str, list] = {}
    for c in chunks:
        by_entity.setdefault(c.entity_path, []).append(c)
    return by_entity


def column(chunks, suffix):
    """All values of the columns whose name ends with ``suffix``, over the given chunks, as Python lists."""
    out = []
    for c in chunks:
        rb = c.to_record_batch()
        for name in rb.schema.names:
            if name.endswith(suffix):
                out.extend(rb.column(name).to_pylist())
    return out


def test_rrd_reads_back_with_every_entity(tmp_path):
    frames = pass_frames(PLANTS, out_and_back(30))
    path = tmp_path / "pass.rrd"
    spray = SprayStage(SprayConfig(nozzle_row_px=150.0), gsd_mm=1.4)
    with RerunSink(path) as rec:
        for tf in frames:
            spray(tf)
            rec.write(tf)
    ents = read_rrd(path)
    for e in ("/camera/image", "/camera/image/plants", "/camera/image/boxes", "/camera/image/sprays", "/",
              "/stats/plants_in_view", "/stats/unique_plants", "/stats/sprays", "/sprayer"):  # fmt: skip
        assert e in ents, f"{e} missing from {sorted(ents)}"
    image_chunks = ents["/camera/image"]
    assert sum(c.num_rows for c in image_chunks) == len(frames)
    assert {"frame", "sensor_time"} <= set(image_chunks[0].timeline_names)
    blobs = [b for b in column(image_chunks, "EncodedImage:blob") if b is not None]
    assert bytes(blobs[0][0]) == frames[0].frame.data  # the original JPEG, not re-encoded
    # the annotation context is static and its latest version names every plant
    ctx = [c for c in ents["/"] if c.is_static]
    assert ctx
    ids_logged = {pid for tf in frames for pid in tf.plant_ids.tolist()}
    text = str(column(ctx, "AnnotationContext:context")[-1])
    for pid in ids_logged:
        assert f"plant {pid}" in text
    sprays = ents["/stats/sprays"]
    values = column(sprays, "Scalars:scalars")
    events = [e for tf in frames for e in tf.sprays]
    assert events and spray.planner.sprays == len(events)
    assert values[-1] == [float(len(events))] and len(values) == len(frames)
    unique = column(ents["/stats/unique_plants"], "Scalars:scalars")
    assert unique[-1] == [float(len(ids_logged))]
    area_entities = [e for e in ents if e.startswith("/plants/")]
    assert sorted(int(e.split("/")[2]) for e in area_entities) == sorted(ids_logged)
    # one spray point per planned spray, at the sprayed plant's centroid, in the frame it was planned
    planned = {(e.frame, round(e.x_px, 3), round(e.y_px, 3)) for e in events}
    logged = set()
    for c in ents["/camera/image/sprays"]:
        rb = c.to_record_batch()
        frames_col = rb.column("frame").to_pylist()
        for name in rb.schema.names:
            if name.endswith("Points2D:positions"):
                for f, pts in zip(frames_col, rb.column(name).to_pylist(), strict=True):
                    logged |= {(f, round(p[0], 3), round(p[1], 3)) for p in pts or []}
    assert logged == planned
    assert np.all(np.diff([tf.frame.index for tf in frames]) == 1)
