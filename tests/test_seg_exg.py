"""The default (vegetation index) segmenter: real images, drawn scenes, config."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tracking.errors import ConfigError, ModelError
from tracking.segment import make_segmenter
from tracking.segment.exg import ExgConfig, ExgSegmenter, otsu_bin

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
SOIL = (70, 95, 120)  # BGR brown
LEAF = (40, 170, 70)  # BGR green

# the 13 seedlings of lettucemots_0003_000000.jpg (x, y, w, h), from data/real/README.md
LETTUCE_BOXES = [
    (291, 8, 32, 64), (465, 48, 40, 48), (271, 170, 68, 74), (455, 240, 42, 48), (299, 344, 50, 45),
    (467, 427, 42, 42), (271, 520, 70, 48), (447, 592, 68, 29), (305, 682, 54, 38), (455, 727, 40, 56),
    (305, 844, 36, 68), (459, 900, 46, 76), (299, 1002, 62, 55),
]  # fmt: skip


def _real(name: str) -> np.ndarray:
    path = REAL / name
    if not path.exists():
        pytest.skip(f"{path} not available")
    img = cv2.imread(str(path))
    assert img is not None
    return img


def _boxes_hit(mask: np.ndarray, boxes: list[tuple[int, int, int, int]]) -> list[int]:
    return [k for k, (x, y, w, h) in enumerate(boxes) if mask[y : y + h, x : x + w].any()]


def test_lettucemots_frame_gives_13_seedlings_one_per_box():
    inst = make_segmenter("exg")(_real("lettucemots_0003_000000.jpg"))
    assert abs(len(inst) - 13) <= 1
    covered = set()
    for i in range(len(inst)):
        hits = _boxes_hit(inst.full_mask(i), LETTUCE_BOXES)
        assert len(hits) <= 1, f"instance {i} at {inst.boxes[i]} covers seedlings {hits}"
        covered.update(hits)
    assert len(covered) >= 12
    assert np.all(inst.classes == 1)


def test_brassica_tray_gives_18_plants_not_mats_or_labels():
    img = _real("plantcv_brassica_tray.jpg")
    inst = make_segmenter("exg")(img)
    assert abs(len(inst) - 18) <= 1
    # every instance has excess green on average: no blue mat, no white label
    for i in range(len(inst)):
        b, g, r = img[inst.full_mask(i)].astype(float).mean(axis=0)
        assert 2 * g - r - b > 0.2 * (r + g + b), f"instance {i} mean BGR {(b, g, r)} is not a plant"


def _scene(plants: list[tuple[int, int, int]], shape=(540, 405)) -> np.ndarray:
    img = np.empty((*shape, 3), np.uint8)
    img[:] = SOIL
    rng = np.random.default_rng(0)
    img[:] = np.clip(img.astype(int) + rng.integers(-6, 7, img.shape), 0, 255).astype(np.uint8)
    for x, y, r in plants:
        cv2.circle(img, (x, y), r, LEAF, -1)
    return img


def test_touching_discs_are_split_one_per_plant():
    plants = [(100, 120, 45), (180, 120, 45), (260, 130, 45), (120, 360, 30)]
    img = _scene(plants)
    inst = ExgSegmenter()(img)
    assert len(inst) == 4
    centres = np.array([(x, y) for x, y, _ in plants])
    for i in range(len(inst)):
        ys, xs = np.nonzero(inst.full_mask(i))
        c = np.array([xs.mean(), ys.mean()])
        assert np.min(np.linalg.norm(centres - c, axis=1)) < 12
    # no pixel is claimed twice
    total = sum(int(m.sum()) for m in inst.masks)
    assert total == int((inst.label_image() > 0).sum())


def test_two_leaf_seedling_is_not_split_specks_drop_and_weeds_over_2cm2_stay():
    img = _scene([])
    # a seedling: two thin leaves meeting at the stem
    cv2.ellipse(img, (200, 200), (40, 8), 30, 0, 360, LEAF, -1)
    cv2.ellipse(img, (200, 200), (40, 8), 150, 0, 360, LEAF, -1)
    cv2.circle(img, (100, 420), 30, LEAF, -1)
    cv2.circle(img, (300, 420), 30, LEAF, -1)
    cv2.circle(img, (300, 100), 7, LEAF, -1)  # weed: ~150 px (≈ 3 cm² at 1.4 mm/px), ~5 % of a plant: kept
    cv2.circle(img, (60, 300), 5, LEAF, -1)  # ~80 px: over min_area_px, but small next to the plants
    img[50:52, 50:52] = LEAF  # speck
    inst = ExgSegmenter()(img)
    assert len(inst) == 4
    tops = sorted(int(b[1]) for b in inst.boxes)
    assert 85 <= tops[0] <= 95 and tops[1] > 150  # the weed; not the small piece nor the speck
    assert len(ExgSegmenter(ExgConfig(keep_area_px=10_000))(img)) == 3  # the relative filter alone drops the weed


def test_a_small_piece_cut_by_the_image_edge_still_drops():
    img = _scene([])
    for x in (100, 300):
        cv2.circle(img, (x, 300), 60, LEAF, -1)  # two big plants: ~11300 px each
    cv2.circle(img, (200, 4), 10, LEAF, -1)  # a leaf tip at the top edge: ~200 px, under 5 % of a plant
    cv2.circle(img, (200, 150), 10, LEAF, -1)  # the same piece clear of the edge: a weed, kept
    tops = sorted(int(b[1]) for b in ExgSegmenter()(img).boxes)
    assert len(tops) == 3 and 135 <= tops[0] <= 145


def test_soil_only_image_is_empty_and_shape_is_kept():
    img = _scene([])
    inst = ExgSegmenter()(img)
    assert len(inst) == 0 and inst.image_shape == img.shape[:2]


@pytest.mark.parametrize("index", ["exg", "exgr", "cive"])
@pytest.mark.parametrize("scale", [0.5, 1.0])
def test_every_index_and_scale_finds_drawn_plants(index, scale):
    img = _scene([(100, 100, 35), (300, 300, 40), (120, 450, 25)])
    inst = ExgSegmenter(ExgConfig(index=index, scale=scale))(img)
    assert len(inst) == 3
    truth = np.zeros(img.shape[:2], np.uint8)
    for x, y, r in [(100, 100, 35), (300, 300, 40), (120, 450, 25)]:
        cv2.circle(truth, (x, y), r, 1, -1)
    pred = inst.label_image() > 0
    iou = (pred & (truth > 0)).sum() / (pred | (truth > 0)).sum()
    assert iou > 0.9


def test_make_segmenter_config_mapping_and_errors():
    seg = make_segmenter("exg", {"index": "cive", "close_px": 5})
    assert seg.config == ExgConfig(index="cive", close_px=5)
    with pytest.raises(ConfigError, match="unknown key"):
        make_segmenter("exg", {"bogus": 1})
    with pytest.raises(ConfigError, match="index"):
        make_segmenter("exg", {"index": "ndvi"})
    with pytest.raises(ModelError, match="unknown segmenter"):
        make_segmenter("yolo")


def test_rejects_non_bgr_input():
    with pytest.raises(ValueError, match="BGR uint8"):
        ExgSegmenter()(np.zeros((10, 10), np.uint8))


def test_otsu_bin_equals_opencv():
    rng = np.random.default_rng(3)
    for _ in range(10):
        soil = rng.normal(60, 10, 5000)
        plants = rng.normal(rng.uniform(100, 200), 15, int(rng.uniform(20, 3000)))
        q = np.concatenate([soil, plants]).clip(0, 255).astype(np.uint8)
        t, _ = cv2.threshold(q.reshape(1, -1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        assert otsu_bin(np.bincount(q, minlength=256)) == t
    assert otsu_bin(np.zeros(256)) is None


@pytest.mark.parametrize("shape", [(1, 1), (2, 3), (5, 7), (200, 100)])
@pytest.mark.parametrize("colour", [(0, 0, 0), LEAF, (255, 255, 255)])
def test_tiny_and_uniform_images(shape, colour):
    img = np.empty((*shape, 3), np.uint8)
    img[:] = colour
    inst = ExgSegmenter()(img)
    assert inst.image_shape == shape
    # all green and big enough: one plant filling the frame; otherwise nothing
    expected = 1 if colour == LEAF and shape[0] * shape[1] >= 60 * 4 else 0
    assert len(inst) == expected
    if expected:
        assert int(inst.areas[0]) == shape[0] * shape[1]


def _dark_furrow_scene(rng: np.random.Generator) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Lit soil with three leaves (one in a shadow), a dark furrow whose noise is blotchy and greenish in
    places, and a blue-green piece of plastic: the leaves' centres."""
    img = np.full((400, 400, 3), (118, 124, 134), np.uint8)
    img[:, :140] = (24, 25, 28)  # the furrow in the bed's shadow: R + G + B ~ 77
    blotch = cv2.resize(rng.normal(0, 1.0, (40, 40, 3)).astype(np.float32), (140, 400), interpolation=cv2.INTER_CUBIC)
    img[:, :140] = np.clip(img[:, :140] + blotch * 2.5 + np.float32([0, 2, 0]), 0, 255).astype(np.uint8)
    cv2.fillPoly(img, [np.array([[60, 300], [95, 290], [110, 330], [70, 345]], np.int32)], (150, 130, 55))
    leaves = [(220, 100), (300, 250), (210, 320)]
    for x, y in leaves:
        cv2.ellipse(img, (x, y), (28, 16), 30, 0, 360, (100, 152, 118), -1)
    img[280:360, 170:260] = (img[280:360, 170:260] * 0.45).astype(np.uint8)  # the robot's shadow on a leaf
    grain = rng.integers(-8, 9, img[:, 140:].shape)  # the bed's soil texture
    img[:, 140:] = np.clip(img[:, 140:].astype(int) + grain, 0, 255).astype(np.uint8)
    return img, leaves


def test_dark_pixels_and_blue_plastic_are_not_plants():
    img, leaves = _dark_furrow_scene(np.random.default_rng(0))
    legacy = ExgSegmenter(ExgConfig(dark_floor=1, green_over_blue=False))(img)
    assert len(legacy) > 3  # the plain chromaticity finds "plants" in the furrow and the plastic
    inst = ExgSegmenter()(img)
    assert len(inst) == 3
    lab = inst.label_image()
    assert sorted(int(lab[y, x]) for x, y in leaves) == [1, 2, 3]  # the shadowed leaf too
    assert not lab[:, :140].any()


def test_rim_follows_half_cover_on_lit_and_shadowed_ground():
    """A leaf across lit and shadowed ground, its outline columns mixed at 30 % and 70 % leaf: the mask takes the
    70 % columns and not the 30 % ones on both sides (the chromatic index alone keeps both in the shadow)."""
    lit, dark = np.array((150, 160, 170), np.float32), np.array((25, 28, 32), np.float32)
    leaf = np.array(LEAF, np.float32)
    img = np.empty((200, 240, 3), np.float32)
    img[:100], img[100:] = lit, dark
    img[20:180, 80:160] = leaf
    for col, cover in ((78, 0.3), (79, 0.7), (160, 0.7), (161, 0.3)):
        for rows, ground in ((slice(20, 100), lit), (slice(100, 180), dark)):
            img[rows, col] = cover * leaf + (1 - cover) * ground
    img = np.clip(img, 0, 255).astype(np.uint8)

    def columns(cfg: ExgConfig) -> dict[str, np.ndarray]:
        inst = ExgSegmenter(cfg)(img)
        assert len(inst) == 1
        m = inst.full_mask(0)
        return {"lit": m[40:90].all(axis=0), "dark": m[110:170].all(axis=0)}

    for cfg in (ExgConfig(rim_cover=0.5, rim_window_px=0), ExgConfig(rim_cover=0.5)):  # the crop's means, a box's
        for side, full in columns(cfg).items():
            assert full[79] and full[160] and full[100], (side, cfg.rim_window_px)
            assert not full[78] and not full[161], (side, cfg.rim_window_px)
    assert columns(ExgConfig(rim_cover=None))["dark"][[78, 161]].all()  # the index test: what the cover test corrects
    off = ExgSegmenter(ExgConfig(rim_cover=0.0))(img)  # 0 (a TOML file has no None): the index test too
    assert np.array_equal(off.full_mask(0), ExgSegmenter(ExgConfig(rim_cover=None))(img).full_mask(0))
    with pytest.raises(ValueError, match="rim_cover"):
        ExgConfig(rim_cover=1.0)


def test_bench_seg_overrides_parse_none_bools_and_numbers():
    from analysis.bench_seg import exg_overrides

    got = exg_overrides(["rim_cover=none", "green_over_blue=false", "dark_floor=1", "split_weight=0.25"])
    assert got == {"rim_cover": None, "green_over_blue": False, "dark_floor": 1, "split_weight": 0.25}
    assert ExgConfig(**exg_overrides(["rim_cover=None"])).rim_cover is None
