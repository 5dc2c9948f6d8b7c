"""The simulated bed: stages, touching neighbours, one colour family, rows and spacing, weeds, wheels."""

from __future__ import annotations

import numpy as np
import pytest

from replay.simulate import SimConfig
from replay.simulate.camera import WHEEL_BAND
from replay.simulate.core import build_scene


@pytest.fixture(scope="module")
def scenes():
    return {
        st: build_scene(SimConfig(stage=st, frames=8, seed=2, realism="clean"))
        for st in ("seedling", "rosette", "heading")
    }


def _touching(labels: np.ndarray) -> set[int]:
    lab = labels.astype(np.int64)
    out: set[int] = set()
    for a, b in ((lab[:, 1:], lab[:, :-1]), (lab[1:, :], lab[:-1, :])):
        m = (a > 0) & (b > 0) & (a != b)
        out |= set(a[m].tolist()) | set(b[m].tolist())
    return out


def test_stages_grow_and_heading_neighbours_touch(scenes):
    areas = {st: float(np.median(s.field.area_cm2)) for st, s in scenes.items()}
    assert areas["seedling"] < areas["rosette"] < areas["heading"]
    assert not _touching(scenes["seedling"].field.labels)
    heading = scenes["heading"].field
    assert len(_touching(heading.labels)) >= 0.8 * len(heading.plants)


def test_rows_and_spacing(scenes):
    for scene in scenes.values():
        plants = scene.field.plants
        for row in (0, 1):
            along = np.sort([p.along_m for p in plants if p.row == row])
            gaps = np.diff(along)
            assert gaps.min() > 0.12 and gaps.max() < 0.28 and 0.15 <= np.median(gaps) <= 0.25
        gap = np.mean([p.across_m for p in plants if p.row == 1]) - np.mean([p.across_m for p in plants if p.row == 0])
        assert 0.24 < gap < 0.31


def test_one_colour_family_but_individual_shapes(scenes):
    scene = scenes["rosette"]
    lab, col = scene.field.labels, scene.field.colour.astype(np.float64)
    means = np.array([col[lab == p.number].mean(0) for p in scene.field.plants])
    soil = col[lab == 0].mean(0)
    spread = means.std(0).max()
    assert spread < 6.0 and np.abs(means.mean(0) - soil).max() > 8 * spread  # colour cannot tell plants apart
    shapes = {(len(p.leaves), round(p.leaves[0].length_mm, 1), round(p.orientation_deg)) for p in scene.field.plants}
    assert len(shapes) == len(scene.field.plants)
    assert np.std(scene.field.area_cm2) / np.mean(scene.field.area_cm2) > 0.08


def test_wheels_cover_the_bottom_corners_and_hide_plants(scenes):
    img, labels = scenes["heading"].render(3)
    band = slice(1080 - WHEEL_BAND, 1080)
    mask = scenes["heading"].camera.wheel_mask
    assert mask[:, :60].mean() > 0.5 and mask[:, -60:].mean() > 0.5 and not mask[:, 200:610].any()
    assert not labels[band][mask].any()
    assert img[band][mask].std() > 20  # tyre and rim, not one flat colour


def test_weeds_are_green_but_not_ground_truth(scenes):
    plain = scenes["rosette"]
    weedy = build_scene(SimConfig(stage="rosette", frames=8, seed=2, weeds=2.0, realism="clean"))
    assert np.array_equal(plain.field.labels, weedy.field.labels)
    f = weedy.field.colour.astype(np.int32)
    exg = 2 * f[..., 1] - f[..., 0] - f[..., 2]
    g = plain.field.colour.astype(np.int32)
    exg0 = 2 * g[..., 1] - g[..., 0] - g[..., 2]
    soil = plain.field.labels == 0
    assert (exg[soil] > 30).sum() > 20 * (exg0[soil] > 30).sum() + 500


def test_cloudy_is_flatter_than_sunny(scenes):
    sunny = scenes["rosette"].render(0)[0]
    cloudy = build_scene(SimConfig(stage="rosette", frames=8, seed=2, light="cloudy", realism="clean")).render(0)[0]
    assert sunny[200:800, 250:560].std() > 1.3 * cloudy[200:800, 250:560].std()
