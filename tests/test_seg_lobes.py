"""Splitting off vegetation beyond a plant's body (tracking.segment.lobes)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracking.instances import Instances
from tracking.segment.lobes import LobeConfig, neighbour_pieces, sector_far, split_lobes


def _disc(img: np.ndarray, centre: tuple[int, int], r: int) -> None:
    cv2.circle(img, centre, r, 1, thickness=-1)


def _one(mask: np.ndarray) -> Instances:
    return Instances.from_crops([mask.astype(bool)], [(0, 0)], mask.shape)


def test_weed_touching_a_plant_is_split_off() -> None:
    m = np.zeros((200, 200), np.uint8)
    _disc(m, (80, 100), 40)  # the plant
    _disc(m, (80 + 40 + 6 + 22, 100), 22)  # a weed beside it ...
    cv2.line(m, (118, 100), (128, 100), 1, thickness=3)  # ... that a leaf tip touches
    out = split_lobes(_one(m))
    assert len(out) == 2
    areas = sorted(int(k.sum()) for k in out.masks)
    weed = int(np.pi * 22**2)
    assert abs(areas[0] - weed) < 0.25 * weed
    assert out.boxes[int(np.argmin([k.sum() for k in out.masks])), 0] >= 118
    assert sum(areas) == int(m.sum())  # every pixel kept, none twice


def test_round_plant_and_its_leaves_stay_one() -> None:
    m = np.zeros((200, 200), np.uint8)
    _disc(m, (100, 100), 40)
    for a in np.linspace(0, 2 * np.pi, 6, endpoint=False):  # leaves reaching out all round
        tip = (int(100 + 55 * np.cos(a)), int(100 + 55 * np.sin(a)))
        cv2.line(m, (100, 100), tip, 1, thickness=14)
    inst = _one(m)
    assert split_lobes(inst) is inst


def test_lobe_joined_along_a_wide_neck_stays() -> None:
    m = np.zeros((200, 240), np.uint8)
    _disc(m, (80, 100), 40)
    cv2.rectangle(m, (110, 75), (145, 125), 1, thickness=-1)  # a broad leaf: joined along its whole width
    assert neighbour_pieces(m.astype(bool)) is None


def test_small_or_single_pieces_and_disabled() -> None:
    m = np.zeros((60, 60), np.uint8)
    _disc(m, (30, 30), 8)
    assert neighbour_pieces(m.astype(bool)) is None  # under the size floor
    big = np.zeros((200, 200), np.uint8)
    _disc(big, (80, 100), 40)
    _disc(big, (132, 100), 12)
    inst = _one(big)
    assert split_lobes(inst, LobeConfig(enabled=False)) is inst
    assert len(split_lobes(Instances.empty((10, 10)))) == 0


def test_bad_config() -> None:
    with pytest.raises(ValueError):
        LobeConfig(max_share=1.5)
    with pytest.raises(ValueError):
        LobeConfig(sectors=2)


def test_a_seedling_sized_detection_stays_whole() -> None:
    m = np.zeros((100, 100), np.uint8)
    _disc(m, (40, 50), 18)  # under min_body_px: no round body to measure
    _disc(m, (40 + 18 + 3 + 10, 50), 10)
    cv2.line(m, (57, 50), (62, 50), 1, thickness=3)
    assert neighbour_pieces(m.astype(bool)) is None
    assert neighbour_pieces(m.astype(bool), LobeConfig(min_body_px=0, min_area_px=50)) is not None


def test_a_head_sheds_its_weed_unless_over_max_body() -> None:
    m = np.zeros((300, 300), np.uint8)
    _disc(m, (120, 150), 70)  # a heading plant's size (≈ 15,000 px)
    _disc(m, (120 + 70 + 6 + 25, 150), 25)  # a weed its leaf tip touches
    cv2.line(m, (188, 150), (198, 150), 1, thickness=3)
    groups = neighbour_pieces(m.astype(bool))
    assert groups is not None and int(groups.max()) == 1
    assert abs(int((groups == 1).sum()) - int(np.pi * 25**2)) < 0.25 * np.pi * 25**2
    assert neighbour_pieces(m.astype(bool), LobeConfig(max_body_px=12000)) is None


def test_the_tracker_config_switches_the_split_in_the_pipeline() -> None:
    import dataclasses

    from replay.pipeline import Prepared, track_prepared
    from replay.records import Frame
    from tracking.config import preset
    from tracking.tracker import make_tracker

    m = np.zeros((200, 200), np.uint8)
    _disc(m, (80, 100), 40)  # a plant with a weed a leaf tip touches (as above), mid-image
    _disc(m, (148, 100), 22)
    cv2.line(m, (118, 100), (128, 100), 1, thickness=3)
    shape = (600, 500)
    inst = Instances.from_crops([m.astype(bool)], [(150, 200)], shape)
    image = np.zeros((*shape, 3), np.uint8)

    def tracked(cfg) -> list[int]:
        frames = [Prepared(Frame(k, k * 66_666_667, image, "/cam", "test"), inst, 0.0, 0.0, 0.0) for k in range(3)]
        return [len(tf.instances) for tf in track_prepared(frames, make_tracker(cfg), keep_untracked=True)]

    field = preset("field")
    assert tracked(field) == [2, 2, 2]
    assert tracked(dataclasses.replace(field, lobes=LobeConfig(enabled=False))) == [1, 1, 1]


def _far_all(dy: np.ndarray, dx: np.ndarray, rho: np.ndarray, sectors: int) -> np.ndarray:
    sector = ((np.arctan2(dy, dx) + np.float32(np.pi)) * np.float32(sectors / (2 * np.pi))).astype(np.int64)
    far = np.zeros(sectors, np.float32)
    np.maximum.at(far, sector % sectors, rho)
    return far


@pytest.mark.parametrize("inner", [0.0, 5.0, 12.0, 30.0, 1e6])
def test_sector_far_binning_only_outer_pixels_gives_the_same_numbers(inner: float) -> None:
    rng = np.random.default_rng(3)
    mask = np.zeros((61, 81), bool)
    cv2.ellipse(mask.view(np.uint8), (40, 30), (25, 14), 20.0, 0, 360, 1, -1)
    mask[rng.random(mask.shape) < 0.05] = True  # stray pixels far out in some sectors
    mask[30, 40:] = True  # a spike: one sector much farther than the rest
    ys, xs = np.nonzero(mask)
    dy, dx = (ys - 30).astype(np.float32), (xs - 40).astype(np.float32)
    rho = np.sqrt(dx * dx + dy * dy)
    want = _far_all(dy, dx, rho, 36)
    got = sector_far(dy, dx, rho, 36, inner)
    assert got.dtype == np.float32 and np.array_equal(got, want)
    # a sector with no pixel beyond ``inner`` falls back to binning every pixel (its farthest may lie inside)
    part = np.abs(np.arctan2(dy, dx)) > 0.5  # one wedge holds only the core's pixels
    part |= rho < 3
    far = sector_far(dy[part], dx[part], rho[part], 36, 4.0)
    assert np.array_equal(far, _far_all(dy[part], dx[part], rho[part], 36))


def test_weed_straddling_the_plants_rim_is_split_off() -> None:
    m = np.zeros((240, 240), np.uint8)
    _disc(m, (100, 120), 50)  # the plant
    _disc(m, (160, 120), 15)  # a weed centred at 1.2 plant radii: half of it inside the plant's outline
    out = split_lobes(_one(m))
    assert len(out) == 2
    weed = out.masks[int(np.argmin([k.sum() for k in out.masks]))]
    assert 0.3 * np.pi * 15**2 < weed.sum() < 1.2 * np.pi * 15**2
    assert sum(int(k.sum()) for k in out.masks) == int(m.sum())


def test_many_pieces_beyond_the_reach_are_the_plants_leaves() -> None:
    m = np.zeros((240, 240), np.uint8)
    _disc(m, (120, 120), 50)
    for a in np.linspace(0, 2 * np.pi, 3, endpoint=False):  # three rim bumps all round: leaves, not weeds
        _disc(m, (int(120 + 60 * np.cos(a)), int(120 + 60 * np.sin(a))), 15)
    assert neighbour_pieces(m.astype(bool)) is None
    assert neighbour_pieces(m.astype(bool), LobeConfig(max_pieces=3)) is not None
