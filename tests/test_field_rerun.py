"""pass.rrd's field/map view: plants at their field positions and the camera footprint."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from replay.records import Frame, TrackedFrame
from replay.sinks.rerun_sink import RerunSink
from tracking.assignment import Plants
from tracking.config import preset
from tracking.fieldmap import footprint_xy, map_xy
from tracking.instances import Instances
from tracking.tracker import features_for

rr = pytest.importorskip("rerun")


def test_map_coordinates_put_forward_up():
    assert map_xy(np.array([[2.0, 0.5]])).tolist() == [[0.5, -2.0]]
    fp = footprint_xy((1.0, 0.0), (1080, 810), 1.4)
    assert fp.shape == (5, 2) and np.allclose(fp[0], fp[-1])
    assert np.allclose(fp[:, 0].min(), -0.405 * 1.4) and np.allclose(-fp[:, 1].max(), 1.0 - 0.54 * 1.4)


def test_field_map_entities(tmp_path):
    h, w = 120, 90
    masks = np.zeros((2, h, w), bool)
    masks[0, 10:30, 10:30] = True
    masks[1, 60:80, 50:70] = True
    inst = Instances.from_full_masks(masks)
    shape = features_for(inst, preset("field").features)
    path = tmp_path / "pass.rrd"
    with RerunSink(path, gsd_mm=1.4) as sink:
        for k in range(3):
            frame = Frame(index=k, t_ns=k * 66_666_667, image=np.zeros((h, w, 3), np.uint8), topic="/c", source="t")
            xy = np.array([[0.1 * k, -0.05], [0.1 * k - 0.2, 0.05]])
            plants = Plants(inst, shape, np.array([1, 2]), np.array([1, 1], np.int8), xy)
            tf = TrackedFrame(frame, plants, camera_xy=(0.1 * k, 0.0))
            sink.write(tf)
    ents: dict[str, int] = defaultdict(int)
    for c in rr.chunk.RrdReader(path).stream().to_chunks():
        ents[c.entity_path] += c.num_rows
    assert ents["/field/map/camera"] == 3 and ents["/field/map/in_view"] == 3
    assert ents["/field/map/plants"] == 1  # static, at the end
