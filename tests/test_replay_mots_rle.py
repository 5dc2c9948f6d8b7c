"""encode_rles (from crops) gives exactly pycocotools' encoding of the full-frame masks."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pycocotools import mask as mask_utils

from replay.mots import encode_rles
from tracking.instances import Instances


def reference(inst: Instances) -> list[str]:
    return [
        mask_utils.encode(np.asfortranarray(inst.full_mask(i).astype(np.uint8)))["counts"].decode("ascii")
        for i in range(len(inst))
    ]


@settings(max_examples=60, deadline=None)
@given(
    h=st.integers(1, 40),
    w=st.integers(1, 40),
    seed=st.integers(0, 2**31),
    density=st.floats(0.05, 1.0),
)
def test_matches_pycocotools(h, w, seed, density):
    rng = np.random.default_rng(seed)
    labels = np.where(rng.random((h, w)) < density, rng.integers(1, 4, (h, w)), 0)
    inst = Instances.from_label_image(labels)
    assert encode_rles(inst) == reference(inst)


def test_edges_and_full_columns():
    h, w = 30, 20
    full = np.ones((h, w), bool)  # one run over the whole image
    corner = np.zeros((h, w), bool)
    corner[-3:, -2:] = True  # ends on the last pixel
    first = np.zeros((h, w), bool)
    first[:4, :3] = True  # starts on the first pixel
    cols = np.zeros((h, w), bool)
    cols[:, 5:8] = True  # full-height columns: one run across three columns
    for m in (full, corner, first, cols):
        inst = Instances.from_full_masks([m])
        assert encode_rles(inst) == reference(inst)
    assert encode_rles(Instances.empty((h, w))) == []
