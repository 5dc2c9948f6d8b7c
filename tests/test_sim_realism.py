"""The simulator's profiles: clean reproduces generator 1.0 byte for byte; field is realistic with exact truth."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from replay.mots import read_mots
from replay.simulate import SimConfig, simulate
from replay.simulate.core import WEED_ID0, build_scene

# sha256 over (name, bytes) of every file but scene.json and the parquet, then gt_plants.parquet as CSV,
# written by generator 1.0 (commit 7549a9e, before the field profile existed)
CLEAN_SHA256 = {
    ("seedling", "folder"): "01f993bbceb4f7c0240756292bb2eb48426f743073bbc17dda0622e3af24b820",
    ("heading", "mcap"): "99c72fd67787af07ef6b32bffa7852c72f08a47cff7dbf3d8027de472e428f7f",
}


def _digest(out: Path) -> str:
    h = hashlib.sha256()
    files = sorted(p for p in out.rglob("*") if p.is_file() and p.name != "scene.json" and p.suffix != ".parquet")
    for p in files:
        h.update(p.relative_to(out).as_posix().encode())
        h.update(p.read_bytes())
    h.update(pl.read_parquet(out / "gt_plants.parquet").write_csv().encode())
    return h.hexdigest()


@pytest.mark.parametrize(("stage", "fmt"), sorted(CLEAN_SHA256))
def test_clean_is_generator_1_0_byte_for_byte(tmp_path, stage, fmt):
    cfg = SimConfig(stage=stage, frames=4, seed=5, format=fmt, weeds=0.5, sprayer_faults=0.2, realism="clean")
    out = tmp_path / stage
    simulate(out, cfg)
    assert _digest(out) == CLEAN_SHA256[(stage, fmt)]
    assert not (out / "gt_weeds.parquet").exists()


def test_field_is_the_default_and_deterministic(tmp_path):
    assert SimConfig().realism == "field"
    cfg = SimConfig(stage="seedling", frames=3, seed=4, format="folder")
    a, b = simulate(tmp_path / "a", cfg), simulate(tmp_path / "b", cfg)
    assert _digest(a.outdir) == _digest(b.outdir)
    assert (a.outdir / "scene.json").read_bytes() == (b.outdir / "scene.json").read_bytes()
    assert pl.read_parquet(a.outdir / "gt_weeds.parquet").equals(pl.read_parquet(b.outdir / "gt_weeds.parquet"))


@pytest.fixture(scope="module")
def field_scene():
    return build_scene(SimConfig(stage="seedling", frames=30, seed=3, realism="field"))


def test_field_truth_is_the_rendered_pixels_crops_and_weeds(sim_drive):
    out = sim_drive(stage="seedling", frames=20, realism="field", fmt="folder")
    scene = build_scene(SimConfig(**json.loads((out / "scene.json").read_text())["config"]))
    crops = read_mots(out / "gt.txt")
    weeds = read_mots(out / "gt.txt", class_ids=(2,))
    n = len(scene.field.plants)
    for k in (0, 12):
        _, labels = scene.render(k)
        for frames, lo, hi, id0 in ((crops, 1, n, 1000), (weeds, n + 1, n + len(scene.field.weeds), WEED_ID0 - n)):
            got = frames[k]
            numbers = np.unique(labels[(labels >= lo) & (labels <= hi)])
            assert sorted(got.ids.tolist()) == sorted((numbers + id0).tolist())
            for i, oid in enumerate(got.ids):
                assert np.array_equal(got.instances.full_mask(i), labels == oid - id0)
    table = pl.read_parquet(out / "gt_weeds.parquet")
    assert set(table["weed_id"]) == set(np.concatenate([f.ids for f in weeds.values()]).tolist())
    assert set(table["zone"]) >= {"furrow", "between_rows"}
    assert (table["area_cm2"] > 0).all()


def test_plants_of_one_stage_look_alike(field_scene):
    clean = build_scene(SimConfig(stage="seedling", frames=30, seed=3, realism="clean"))

    def spread(scene) -> float:
        lengths = np.array([max(lf.length_mm for lf in p.leaves) for p in scene.field.plants])
        return float(lengths.std() / lengths.mean())

    assert spread(field_scene) < 0.5 * spread(clean)
    assert len({len(p.leaves) for p in field_scene.field.plants}) == 1  # seedlings: 2 cotyledons + 2 leaves


def test_weeds_of_every_size_up_to_the_crop(field_scene):
    crop = np.median(field_scene.field.area_cm2)
    own = [w.kind != "neighbour" for w in field_scene.field.weeds]
    area = field_scene.field.weed_area_cm2[own]
    assert area.min() < 0.1 * crop and area.max() > 0.5 * crop and area.max() <= 1.3 * crop


def test_dark_furrows_and_neighbour_plants_at_the_edges(field_scene):
    img, labels = field_scene.render(15)
    grey = img.astype(np.float32).sum(2)
    rows = slice(0, 600)  # above the wheels
    centre, edges = grey[rows, 300:510].mean(), np.r_[grey[rows, :60].ravel(), grey[rows, -60:].ravel()]
    assert np.median(edges) < 0.6 * centre
    n = len(field_scene.field.plants)
    nb = {w.number for w in field_scene.field.weeds if w.kind == "neighbour"}
    cols = np.flatnonzero(np.isin(labels, list(nb)).any(0))
    assert len(cols) and (cols.min() > 700 or cols.max() < 110 or (cols < 110).any() or (cols > 700).any())
    assert labels.max() > n  # weeds in view


def test_leaves_move_and_exposure_changes_between_frames(field_scene):
    import cv2

    from replay.simulate.config import IMAGE_H, IMAGE_W

    diffs = []
    for k in (4, 5, 6):
        _, labels = field_scene.render(k)
        m = field_scene.camera.affine(*field_scene.pose(k))
        rigid = cv2.warpAffine(field_scene.field.labels, m, (IMAGE_W, IMAGE_H), flags=cv2.INTER_NEAREST)
        rigid[IMAGE_H - 340 :][field_scene.camera.wheel_mask] = 0
        a, b = labels > 0, rigid > 0
        iou = (a & b).sum() / (a | b).sum()
        assert 0.6 < iou < 0.98  # the same plants where the pose puts them, but their leaves moved
        diffs.append(int((labels != rigid).sum()))
    assert len(set(diffs)) == 3  # and differently in every frame
    means = [field_scene.render(k)[0].mean() for k in range(0, 30, 3)]
    assert max(means) / min(means) > 1.05  # exposure changes


def test_a_field_plan_is_shared_and_can_lose_and_grow_plants():
    from replay.simulate.fieldreal import build_field_real, plan_field
    from replay.simulate.motion import make_trajectory

    cfg = SimConfig(stage="seedling", frames=3, seed=8)
    traj = make_trajectory(cfg, np.random.default_rng(0))
    plan = plan_field(np.random.default_rng(5), "seedling", -0.6, 0.7)
    a = build_field_real(cfg, np.random.default_rng(1), traj, plan)
    b = build_field_real(cfg, np.random.default_rng(2), traj, plan)  # another date: other soil, weeds, light
    assert [(p.along_m, p.across_m) for p in a.plants] == [(p.along_m, p.across_m) for p in b.plants]
    n = len(plan.spots)
    grown = dataclasses.replace(plan, scales=(1.3,) * n, dead=frozenset({0, 3}))
    c = build_field_real(cfg, np.random.default_rng(1), traj, grown)
    assert len(c.plants) == n - 2
    assert np.median(c.area_cm2) > 1.4 * np.median(a.area_cm2)


def test_field_heads_keep_the_fields_spacing():
    from replay.simulate.lookalike import field_spots, make_layout

    means = {}
    for stage in ("rosette", "heading"):
        bed = make_layout(np.random.default_rng(1), stage)
        spots = field_spots(np.random.default_rng(2), bed, 0.0, 30.0)
        means[stage] = float(np.diff(sorted(a for r, a, _ in spots if r == 0)).mean())
    assert abs(means["rosette"] - 0.21) < 0.02 and abs(means["heading"] - 0.24) < 0.02


def test_soil_on_leaves_is_not_plant_in_the_truth():
    """Splashes and clods cover leaf pixels with soil: those pixels are soil in the labels, the plant's or a
    neighbour's, and no label pixel is left under fully painted soil."""
    from replay.simulate.fieldreal import SOIL, _soil_on_leaves

    leaf = np.array((100.0, 152.0, 118.0), np.float32)
    changed = 0
    for seed in range(20):
        colour = np.broadcast_to(leaf, (80, 80, 3)).copy()
        labels = np.zeros((80, 80), np.uint16)
        labels[20:60, 20:60] = 1
        labels[20:60, 60:70] = 2  # a neighbour's leaf against it
        ys, xs = np.nonzero(labels == 1)
        _soil_on_leaves(np.random.default_rng(seed), colour, labels, 1, ys, xs)
        # soil-coloured: at least 90 % of the way from the leaf to a (0.7-1.05 x) lit clod
        soil = np.abs(colour[..., 1] - colour[..., 0]) < 0.1 * (leaf[1] - leaf[0])
        assert not labels[soil].any(), seed
        changed += int((labels[20:60, 20:60] == 0).sum())
    assert changed > 0 and float(SOIL[1] - SOIL[0]) < 0.1 * float(leaf[1] - leaf[0])
