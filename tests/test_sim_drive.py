"""The simulator: determinism, exact ground truth, formats, back-and-forth, sprayer truth."""

from __future__ import annotations

import json

import cv2
import numpy as np
import polars as pl
import pytest
from sim_helpers import decode, read_images

from replay.mots import read_mots
from replay.simulate import SimConfig, simulate
from replay.simulate.camera import project
from replay.simulate.core import build_scene

FORMATS = ("mcap", "ros2bag", "ros1bag", "folder")


@pytest.mark.slow  # ~13 s loaded; GT bytes of separate renders are compared in test_every_format_reads_back...
def test_same_arguments_same_bytes(tmp_path):
    cfg = SimConfig(
        stage="seedling", frames=5, seed=11, format="folder", weeds=0.5, sprayer_faults=0.3, realism="clean"
    )
    a, b = simulate(tmp_path / "a", cfg), simulate(tmp_path / "b", cfg)
    assert a.gt.read_bytes() == b.gt.read_bytes()
    for k in range(5):
        name = f"images/{k:06d}.jpg"
        assert (a.outdir / name).read_bytes() == (b.outdir / name).read_bytes()
    assert a.scene.read_bytes() == b.scene.read_bytes()
    assert pl.read_parquet(a.plants).equals(pl.read_parquet(b.plants))
    other = build_scene(SimConfig(stage="seedling", frames=5, seed=12, realism="clean"))
    assert not np.array_equal(other.render(0)[1], build_scene(cfg).render(0)[1])


def test_gt_masks_are_the_rendered_plant_pixels(sim_drive):
    out = sim_drive(frames=40)
    scene_json = json.loads((out / "scene.json").read_text())
    gt = read_mots(out / "gt.txt")
    scene = build_scene(SimConfig(**scene_json["config"]))
    assert len(gt) == 40
    for k in (0, 17, 39):
        img, labels = scene.render(k)
        frame = gt[k]
        truth = np.zeros(labels.shape, np.int64)
        for i, oid in enumerate(frame.ids):
            m = frame.instances.full_mask(i)
            assert not (truth[m] > 0).any(), "GT masks overlap"
            truth[m] = oid - 1000
        assert np.array_equal(truth, labels.astype(np.int64))
        # labelled pixels are green lettuce, unlabelled ones soil (no weeds here); the lens blur mixes
        # colours across the one-pixel boundary, so that band is left out
        f = img.astype(np.float32)
        exg = 2 * f[..., 1] - f[..., 0] - f[..., 2]
        plant = (labels > 0).astype(np.uint8)
        core = cv2.erode(plant, np.ones((3, 3), np.uint8)).astype(bool)
        soil = ~cv2.dilate(plant, np.ones((3, 3), np.uint8)).astype(bool)
        assert (exg[core] > 20).mean() > 0.98
        assert (exg[soil] > 20).mean() < 0.001


def test_trajectory_projects_plants_onto_their_masks(sim_drive):
    out = sim_drive(frames=40)
    scene = json.loads((out / "scene.json").read_text())
    plants = pl.read_parquet(out / "gt_plants.parquet")
    gt = read_mots(out / "gt.txt")
    k = 20
    t_ns, a, c, yaw = scene["trajectory"][k]
    frame = gt[k]
    by_id = {int(r["plant_id"]): r for r in plants.iter_rows(named=True)}
    checked = 0
    for i, oid in enumerate(frame.ids):
        x0, y0, x1, y1 = frame.instances.boxes[i]
        if x0 < 5 or y0 < 5 or x1 > 805 or y1 > 1000:  # cut by the image edge or the wheels
            continue
        p = by_id[int(oid)]
        xy = project(np.array(p["along_m"]), np.array(p["across_m"]), (a, c, yaw))
        ys, xs = np.nonzero(frame.instances.masks[i])
        centroid = np.array([xs.mean() + frame.instances.origins[i][0], ys.mean() + frame.instances.origins[i][1]])
        assert np.linalg.norm(centroid - xy) < 12.0  # occlusion by neighbours shifts the visible centroid
        checked += 1
    assert checked >= 6


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_reads_back_the_same_frames(sim_drive, fmt):
    out = sim_drive(frames=12, fmt=fmt, seed=4)
    ref = read_images(sim_drive(frames=12, fmt="folder", seed=4), "folder")
    got = read_images(out, fmt)
    scene = json.loads((out / "scene.json").read_text())
    assert [t for t, _ in got] == [row[0] for row in scene["trajectory"]]
    assert [t for t, _ in got] == [t for t, _ in ref]
    for (_, a), (_, b) in zip(got, ref, strict=True):
        assert a == b
    img = decode(got[0][1])
    assert img.shape == (1080, 810, 3)
    assert (out / "gt.txt").read_bytes() == (sim_drive(frames=12, fmt="folder", seed=4) / "gt.txt").read_bytes()


FAULTY = {"frames": 40, "fmt": "ros2bag", "seed": 5, "sprayer_faults": 0.5, "drop_rate": 0.1}


def test_dropped_frame_is_a_double_time_gap(sim_drive):
    out = sim_drive(**FAULTY)
    scene = json.loads((out / "scene.json").read_text())
    t = np.array([row[0] for row in scene["trajectory"]], np.int64)
    dt = np.diff(t) / 1e9
    assert len(t) == 40
    gaps = np.flatnonzero(dt > 1.5 / 15)
    assert len(gaps) >= 1 and np.allclose(dt[gaps], 2 / 15, atol=2e-3)
    assert np.allclose(np.delete(dt, gaps), 1 / 15, atol=2e-3)
    assert list(gaps) == scene["motion_profile"]["dropped_after_frames"]


def test_back_forth_plants_leave_and_come_back(sim_drive):
    out = sim_drive(motion="back-forth", frames=60)  # the drive of test_track_e2e: rendered once
    gt = read_mots(out / "gt.txt")
    seen: dict[int, list[int]] = {}
    for k, fr in gt.items():
        for oid in fr.ids:
            seen.setdefault(int(oid), []).append(k)
    gaps = {oid: max(np.diff(ks)) for oid, ks in seen.items() if len(ks) > 1}
    returning = [oid for oid, g in gaps.items() if g >= 15]
    assert len(returning) >= 4
    scene = json.loads((out / "scene.json").read_text())
    along = np.array([row[1] for row in scene["trajectory"]])
    assert along.argmax() not in (0, len(along) - 1) and along[-1] < along[0]  # back past the start


def test_forward_speed_and_direction(sim_drive):
    out = sim_drive(frames=40)
    scene = json.loads((out / "scene.json").read_text())
    traj = np.array(scene["trajectory"])
    v = np.diff(traj[:, 1]) / (np.diff(traj[:, 0]) / 1e9)
    assert 0.33 < np.median(v) < 0.42 and v.min() > 0.2
    assert np.abs(traj[:, 2]).max() < 0.05 and np.abs(traj[:, 3]).max() < np.deg2rad(1.5)
    px = traj[:, 1] / (scene["gsd_mm"] / 1000)
    assert 15 < np.median(np.diff(px)) < 20  # about 17 px per frame, plants moving down the image


def test_sprayer_truth_matches_its_log(sim_drive):
    from rosbags.highlevel import AnyReader

    out = sim_drive(**FAULTY)
    plants = pl.read_parquet(out / "gt_plants.parquet")
    with AnyReader([out / "drive"]) as reader:
        conns = [c for c in reader.connections if c.topic == "/sprayer/events"]
        events = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    assert len(events) == int(plants["times_sprayed"].sum()) > 0
    passed = plants.filter(pl.col("passed_nozzle"))
    assert set(passed["times_sprayed"].unique().to_list()) <= {0, 1, 2}
    assert (passed["times_sprayed"] != 1).sum() >= 1  # faults happened
    assert plants.filter(~pl.col("passed_nozzle"))["times_sprayed"].sum() == 0
    assert all(0 <= e.nozzle < 4 and e.dose_ml > 0 for e in events)
    clean = pl.read_parquet(sim_drive(frames=40) / "gt_plants.parquet")
    assert (clean.filter(pl.col("passed_nozzle"))["times_sprayed"] == 1).all()


def test_plants_table_columns(sim_drive):
    out = sim_drive(frames=40)
    plants = pl.read_parquet(out / "gt_plants.parquet")
    for col in ("plant_id", "row", "along_m", "across_m", "area_cm2", "leaf_count", "times_sprayed", "seen_frames"):
        assert col in plants.columns
    gt_ids = {int(i) for fr in read_mots(out / "gt.txt").values() for i in fr.ids}
    assert set(plants["plant_id"].to_list()) == gt_ids
    assert set(plants["row"].unique().to_list()) == {0, 1}
    assert (plants["area_cm2"] > 30).all() and (plants["seen_frames"] > 0).all()


def test_odometry_is_the_base_pose_in_ros_axes(sim_drive):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = sim_drive(frames=40)
    scene = json.loads((out / "scene.json").read_text())
    traj = np.array(scene["trajectory"])
    with open(out / "drive.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        odom = [
            (
                m.log_time,
                o.pose.pose.position.x,
                o.pose.pose.position.y,
                2 * np.arctan2(o.pose.pose.orientation.z, o.pose.pose.orientation.w),
            )
            for _, _, m, o in reader.iter_decoded_messages(topics=["/odom"])
        ]
    odom = np.array(odom, dtype=np.float64)
    assert 1.8 < len(odom) / len(traj) < 2.2  # 30 Hz against 15 FPS
    t = traj[:, 0]
    off = scene["camera_offset_m"]["along"]
    x = np.interp(t, odom[:, 0], odom[:, 1])
    y = np.interp(t, odom[:, 0], odom[:, 2])
    yaw = np.interp(t, odom[:, 0], odom[:, 3])
    assert np.abs((x + off) - traj[:, 1]).max() < 0.03  # scale error and jitter, not a different axis
    assert np.abs(y + traj[:, 2]).max() < 0.01  # y is to the left: -across
    assert np.abs(yaw - traj[:, 3]).max() < 0.01
