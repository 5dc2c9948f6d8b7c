"""The per-frame plant record: one __getitem__ slices every column together; match kinds are an enum."""

from __future__ import annotations

import numpy as np
import pytest

from tracking.assignment import MATCH_KINDS, Assignment, MatchKind, Plants, kind_labels
from tracking.config import preset
from tracking.instances import Instances
from tracking.tracker import features_for


def _plants() -> Plants:
    label = np.zeros((60, 50), np.int32)
    for k in range(4):
        label[5 + 12 * k : 13 + 12 * k, 4 + 10 * k : 10 + 11 * k] = k + 1
    inst = Instances.from_label_image(label)
    shape = features_for(inst, preset("field").features)
    a = Assignment(np.array([7, 0, 3, 9]), np.array([1, -1, 0, 2], np.int8))
    return Plants.of(inst, shape, a).with_field_xy(np.arange(8.0).reshape(4, 2))


@pytest.mark.parametrize("index", [np.array([3, 0]), np.array([True, False, False, True]), slice(None, None, -3)])
def test_one_getitem_slices_every_column(index):
    p = _plants()
    rows = np.arange(4)[index]
    q = p[index]
    assert q.ids.tolist() == p.ids[rows].tolist() and q.kinds.tolist() == p.kinds[rows].tolist()
    assert q.instances.boxes.tolist() == p.instances.boxes[rows].tolist()
    assert q.shape.area.tolist() == p.shape.area[rows].tolist()
    assert q.field_xy is not None and q.field_xy.tolist() == p.field_xy[rows].tolist()  # type: ignore[index]


def test_tracked_drops_the_untracked_and_checks_lengths():
    p = _plants()
    t = p.tracked()
    assert t.ids.tolist() == [7, 3, 9] and len(t.instances) == len(t.shape) == 3
    assert t.tracked() is t
    with pytest.raises(ValueError, match="4 instances"):
        Plants(p.instances, p.shape, p.ids[:3], p.kinds)


def test_match_kinds_name_the_table_values():
    assert MATCH_KINDS == {0: "new", 1: "tracked", 2: "reidentified"}
    assert MatchKind.REIDENTIFIED.label == "reidentified" and MatchKind(-1) is MatchKind.UNTRACKED
    labels = kind_labels(np.array([2, 1, 0, -1, 5], np.int8)).tolist()
    assert labels == ["reidentified", "tracked", "new", "untracked", "unknown"]
