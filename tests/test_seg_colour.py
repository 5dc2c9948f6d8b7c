"""Splitting off a weed of another colour than the plant it touches (tracking.segment.colour)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from tracking.instances import Instances
from tracking.segment.colour import ColourConfig, split_colours
from tracking.segment.lobes import LobeConfig

PALE = (110.0, 170.0, 150.0)  # BGR: a pale yellow-green crop
DEEP = (60.0, 140.0, 70.0)  # a deeper, bluer green weed
SOIL = (70, 90, 110)


def _scene(weed_bgr: tuple[float, float, float] = DEEP, shade: bool = False, seed: int = 0):
    """A 300×300 frame: a plant (disc r 60) and a weed (disc r 22) overlapping its rim; both leaf-textured
    (per-pixel brightness 0.8-1.2 and a little sensor noise). Returns the image, the one mask of both and
    the weed's own mask."""
    rng = np.random.default_rng(seed)
    img = np.empty((300, 300, 3), np.float32)
    img[:] = SOIL
    plant = np.zeros((300, 300), np.uint8)
    cv2.circle(plant, (140, 150), 60, 1, -1)
    weed = np.zeros((300, 300), np.uint8)
    cv2.circle(weed, (140 + 70, 150), 22, 1, -1)
    tex = rng.uniform(0.8, 1.2, (300, 300, 1)).astype(np.float32)
    img[plant > 0] = np.array(PALE, np.float32) * tex[plant > 0]
    img[weed > 0] = np.array(weed_bgr, np.float32) * tex[weed > 0]  # the weed on top
    if shade:  # the plant's left half in a hard shadow: darker, the same hue
        img[:, :130] *= 0.55
    img += rng.normal(0.0, 2.0, img.shape).astype(np.float32)
    both = (plant | weed).astype(bool)
    return np.clip(img, 0, 255).astype(np.uint8), both, weed.astype(bool)


def _one(mask: np.ndarray) -> Instances:
    ys, xs = np.nonzero(mask)
    y0, x0 = int(ys.min()), int(xs.min())
    crop = mask[y0 : ys.max() + 1, x0 : xs.max() + 1]
    return Instances.from_crops([crop], [(x0, y0)], mask.shape)


def _full(inst: Instances, k: int) -> np.ndarray:
    out = np.zeros(inst.image_shape, bool)
    x0, y0 = (int(v) for v in inst.origins[k])
    m = inst.masks[k]
    out[y0 : y0 + m.shape[0], x0 : x0 + m.shape[1]] = m
    return out


def test_a_weed_of_another_colour_is_split_off() -> None:
    img, both, weed = _scene()
    out = split_colours(_one(both), img)
    assert len(out) == 2
    piece = _full(out, 1)
    iou = (piece & weed).sum() / (piece | weed).sum()
    assert iou > 0.8
    assert not (piece & _full(out, 0)).any()
    assert int(sum(m.sum() for m in out.masks)) == int(both.sum())  # every pixel kept, none twice


def test_a_weed_that_looks_like_the_crop_stays_with_it() -> None:
    img, both, _ = _scene(weed_bgr=PALE)  # a volunteer of the crop: no colour cue
    inst = _one(both)
    assert split_colours(inst, img) is inst


def test_a_plants_shaded_half_is_not_split() -> None:
    img, both, _ = _scene(weed_bgr=PALE, shade=True)
    inst = _one(both)
    assert split_colours(inst, img) is inst


def test_a_heart_of_another_colour_at_the_plants_centre_stays() -> None:
    img, both, _ = _scene(weed_bgr=PALE)
    heart = np.zeros(both.shape, np.uint8)
    cv2.circle(heart, (140, 150), 22, 1, -1)
    tex = np.random.default_rng(1).uniform(0.9, 1.1, (int(heart.sum()), 1))
    img[heart > 0] = np.array((100.0, 200.0, 210.0)) * tex  # a yellow heart: two colours, the odd one central
    inst = _one(both)
    assert split_colours(inst, img) is inst
    off = np.zeros(both.shape, np.uint8)  # the same patch off the centre, at the rim: a weed's place
    cv2.circle(off, (140 + 34, 150), 22, 1, -1)
    img2, _, _ = _scene(weed_bgr=PALE)
    img2[off > 0] = np.array((100.0, 200.0, 210.0)) * tex[: int(off.sum())]
    assert len(split_colours(inst, img2)) == 2


def test_a_weed_piece_under_its_share_of_the_detection_stays() -> None:
    img, both, weed = _scene()
    inst = _one(both)
    share = weed.sum() / both.sum()  # about 0.12
    assert len(split_colours(inst, img, ColourConfig(min_area_share=0.8 * share))) == 2
    assert split_colours(inst, img, ColourConfig(min_area_share=1.2 * share)) is inst


def test_small_detections_no_image_and_disabled_are_left_alone() -> None:
    img, both, _ = _scene()
    inst = _one(both)
    assert split_colours(inst, None) is inst
    assert split_colours(inst, img, ColourConfig(enabled=False)) is inst
    assert split_colours(inst, img, ColourConfig(min_body_px=int(both.sum()) + 1)) is inst
    assert len(split_colours(Instances.empty((10, 10)), img)) == 0


def test_a_weed_split_is_the_same_at_any_place_in_the_frame() -> None:
    img, both, weed = _scene()
    big = np.zeros((600, 500, 3), np.uint8)
    big[:] = SOIL
    big[151:451, 77:377] = img  # odd offsets: the sub-grid's phase differs from the crop's
    m = np.zeros((600, 500), bool)
    m[151:451, 77:377] = both
    w = np.zeros((600, 500), bool)
    w[151:451, 77:377] = weed
    out = split_colours(_one(m), big)
    assert len(out) == 2
    piece = _full(out, 1)
    assert (piece & w).sum() / (piece | w).sum() > 0.8


def test_config_is_checked() -> None:
    with pytest.raises(ValueError):
        ColourConfig(max_share=1.2)
    with pytest.raises(ValueError):
        ColourConfig(min_sep=0)
    with pytest.raises(ValueError):
        ColourConfig(step=0)
    with pytest.raises(ValueError):
        ColourConfig(min_area_share=0.5)  # not under max_share
    for bad in ({"min_sep": float("nan")}, {"min_delta": float("nan")}, {"join_px": 10_000}, {"smooth_px": -1}):
        with pytest.raises(ValueError):
            ColourConfig(**bad)


def test_an_image_of_another_shape_is_refused() -> None:
    img, both, _ = _scene()
    with pytest.raises(ValueError, match="BGR image"):
        split_colours(_one(both), img[:, :200])
    with pytest.raises(ValueError, match="BGR image"):
        split_colours(_one(both), img[:, :, 0])


def test_the_tracker_config_switches_the_colour_split_in_the_pipeline() -> None:
    from replay.pipeline import Prepared, track_prepared
    from replay.records import Frame
    from tracking.config import preset
    from tracking.tracker import make_tracker

    img, both, _ = _scene()
    image = np.zeros((600, 500, 3), np.uint8)
    image[:] = SOIL
    image[150:450, 100:400] = img
    m = np.zeros((600, 500), bool)
    m[150:450, 100:400] = both
    inst = _one(m)

    def tracked(cfg) -> list[int]:
        frames = [Prepared(Frame(k, k * 66_666_667, image, "/cam", "test"), inst, 0.0, 0.0, 0.0) for k in range(3)]
        return [len(tf.instances) for tf in track_prepared(frames, make_tracker(cfg), keep_untracked=True)]

    field = preset("field")
    assert tracked(field) == [2, 2, 2]
    # the weed lies at the plant's rim, so the lobe split cuts it off too: with that off, only the colour split does
    no_lobes = dataclasses.replace(field, lobes=LobeConfig(enabled=False))
    assert tracked(no_lobes) == [2, 2, 2]
    assert tracked(dataclasses.replace(no_lobes, colours=ColourConfig(enabled=False))) == [1, 1, 1]


def _fit_reference(xb: np.ndarray, xr: np.ndarray, of: np.ndarray, w: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """The colour fit as first written: weighted sums over every sample, the distance recomputed."""
    safe = np.maximum(np.bincount(of, w, n), 1e-9)
    mb, mr = np.bincount(of, w * xb, n) / safe, np.bincount(of, w * xr, n) / safe
    db, dr = xb - mb[of], xr - mr[of]
    sxx = np.bincount(of, w * db * db, n) / safe + 1e-8
    syy = np.bincount(of, w * dr * dr, n) / safe + 1e-8
    sxy = np.bincount(of, w * db * dr, n) / safe
    det = sxx * syy - sxy**2
    i00, i01, i11 = syy / det, -sxy / det, sxx / det
    return mb, mr, i00, i01, i11, db * db * i00[of] + 2.0 * db * dr * i01[of] + dr * dr * i11[of]


def test_the_colour_fit_is_bit_for_bit_the_weighted_sums() -> None:
    from tracking.segment.colour import _fit

    rng = np.random.default_rng(3)
    xb, xr = rng.uniform(0.1, 0.4, 5000), rng.uniform(0.2, 0.5, 5000)
    of = rng.integers(0, 7, 5000).astype(np.intp)
    cases = [(None, np.ones(5000)), *((w, w) for w in [(rng.random(5000) < 0.9).astype(np.float64)])]
    for w, ref_w in cases:
        for got, ref in zip(_fit(xb, xr, of, w, 8), _fit_reference(xb, xr, of, ref_w, 8), strict=True):
            assert np.array_equal(got, ref)  # the same bits: a change of the sums' order fails here
