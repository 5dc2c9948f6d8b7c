"""``simulate(outdir, cfg)``: render one field pass and write the drive with its exact ground truth."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import cv2
import numpy as np
import polars as pl
from scipy import ndimage

from replay.mots import WEED_CLASS, MotsWriter
from replay.simulate import sprayer as spr
from replay.simulate.camera import CX, CY, PROJECTION, Camera
from replay.simulate.config import (
    CAMERA_HEIGHT_M,
    CAMERA_OFFSET_ALONG_M,
    FPS,
    GENERATOR_VERSION,
    GSD_MM,
    IMAGE_H,
    IMAGE_TOPIC,
    IMAGE_W,
    JPEG_QUALITY,
    ODOM_PER_FRAME,
    ODOM_TOPIC,
    SPRAY_TOPIC,
    SimConfig,
    SimResult,
)
from replay.simulate.field import Field, Population, build_field
from replay.simulate.motion import T0_NS, Trajectory, make_trajectory
from replay.simulate.writers import WRITERS
from replay.sinks.outdir import OutputDir
from tracking.errors import OutputError
from tracking.instances import Instances

WEED_ID0 = 2000  # weed k's id in gt.txt and gt_weeds.parquet is 2000 + k


def simulate(outdir: str | os.PathLike[str], cfg: SimConfig, force: bool = False) -> SimResult:
    """Render ``cfg`` into ``outdir``: the drive, ``gt.txt``, ``gt_plants.parquet`` and ``scene.json``.

    ``outdir`` appears whole or not at all; with ``force`` it replaces only an earlier simulation.
    """
    outdir = Path(outdir)
    with OutputDir(outdir, force, marker="scene.json") as tmp:
        return render_into(tmp, outdir, cfg)


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """Everything a drive is rendered from; frame k is ``camera.render(k, *pose(k))``."""

    cfg: SimConfig
    traj: Trajectory
    field: Field
    camera: Camera
    spray: spr.SprayLog

    def pose(self, k: int) -> tuple[float, float, float]:
        return float(self.traj.along[k]), float(self.traj.across[k]), float(self.traj.yaw[k])

    def render(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame k before JPEG: BGR uint8 and the uint16 label image (plant number, 0 = none)."""
        return self.camera.render(k, *self.pose(k))


def build_scene(cfg: SimConfig, population: Population | None = None, t0_ns: int = T0_NS) -> Scene:
    """The scene of ``cfg``; a season passes its field's ``population`` and the date's start time ``t0_ns``."""
    root = np.random.Generator(np.random.PCG64(cfg.seed))
    traj_rng, field_rng, cam_rng, spray_rng = (
        np.random.Generator(np.random.PCG64(s)) for s in root.integers(0, 2**63, 4)
    )
    traj = make_trajectory(cfg, traj_rng, t0_ns)
    field = build_field(cfg, field_rng, traj, population)
    camera = Camera(field, cfg.light, cam_rng, cfg.realism)
    spray = spr.simulate_sprayer(
        spray_rng,
        traj.t_ns,
        traj.along,
        traj.across,
        field.centroid,
        field.area_cm2,
        cfg.nozzle_offset_m,
        cfg.sprayer_faults,
    )
    return Scene(cfg, traj, field, camera, spray)


def render_into(
    tmp: Path, outdir: Path, cfg: SimConfig, scene: Scene | None = None, extra: dict | None = None
) -> SimResult:
    """Render ``scene`` (default ``build_scene(cfg)``) into ``tmp``; ``extra`` keys are added to scene.json."""
    t_start = time.perf_counter()
    scene = build_scene(cfg) if scene is None else scene
    traj, field, spray = scene.traj, scene.field, scene.spray
    mosaic_s = time.perf_counter() - t_start

    n_plants = len(field.plants)
    n_labels = n_plants + len(field.weeds)
    seen = np.zeros(n_labels + 1, np.int64)
    first = np.full(n_labels + 1, -1, np.int64)
    last = np.full(n_labels + 1, -1, np.int64)
    stage_s: list[tuple[float, float, float, float]] = []
    drive_name, writer_cls = WRITERS[cfg.format]
    oi = si = 0
    n_odom, n_ev = len(traj.odom_t_ns), len(spray.t_ns)
    with writer_cls(tmp / drive_name) as drive, MotsWriter(tmp / "gt.txt") as gt:
        for k in range(len(traj)):
            t = int(traj.t_ns[k])
            while oi < n_odom and traj.odom_t_ns[oi] <= t:
                x, y, yaw = traj.odom_xyyaw[oi]
                drive.odom(int(traj.odom_t_ns[oi]), x, y, yaw, float(traj.odom_speed[oi]))
                oi += 1
            while si < n_ev and spray.t_ns[si] <= t:
                drive.spray(int(spray.t_ns[si]), int(spray.nozzle[si]), float(spray.dose_ml[si]))
                si += 1
            t0 = time.perf_counter()
            img, labels = scene.render(k)
            t1 = time.perf_counter()
            ok, jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            t2 = time.perf_counter()
            if not ok:
                raise OutputError(f"frame {k}: JPEG encoding failed")
            drive.image(t, k, jpeg.tobytes())
            t3 = time.perf_counter()
            numbers, inst = label_instances(labels)
            seen[numbers] += 1
            first[numbers] = np.where(first[numbers] < 0, k, first[numbers])
            last[numbers] = k
            if len(field.weeds) == 0:
                gt.write(k, 1000 + numbers, inst)
            else:  # crops class 1 (id 1000 + plant number), then weeds class 2 (id 2000 + weed number)
                crop = numbers <= n_plants
                gt.write(k, 1000 + numbers[crop], inst.select(crop))
                gt.write(k, WEED_ID0 + numbers[~crop] - n_plants, inst.select(~crop), class_id=WEED_CLASS)
            stage_s.append((t1 - t0, t2 - t1, t3 - t2, time.perf_counter() - t3))
        for j in range(oi, n_odom):
            x, y, yaw = traj.odom_xyyaw[j]
            drive.odom(int(traj.odom_t_ns[j]), x, y, yaw, float(traj.odom_speed[j]))
        for j in range(si, n_ev):
            drive.spray(int(spray.t_ns[j]), int(spray.nozzle[j]), float(spray.dose_ml[j]))

    plants_path = tmp / "gt_plants.parquet"
    _plants_table(field, spray, seen, first, last).write_parquet(plants_path)
    final_extra = []
    if field.weeds:
        weeds_table(field, seen, first, last).write_parquet(tmp / "gt_weeds.parquet")
        final_extra.append(outdir / "gt_weeds.parquet")
    scene_doc = {**_scene(cfg, traj, field, drive_name), **(extra or {})}
    (tmp / "scene.json").write_text(json.dumps(scene_doc, indent=1) + "\n")
    total = time.perf_counter() - t_start
    final = [outdir / drive_name, outdir / "gt.txt", outdir / "gt_plants.parquet", outdir / "scene.json"]
    final += final_extra
    return SimResult(
        outdir=outdir,
        drive=final[0],
        gt=final[1],
        plants=final[2],
        scene=final[3],
        frames=len(traj),
        dropped_frames=traj.dropped,
        plant_count=int((seen[1 : n_plants + 1] > 0).sum()),
        spray_events=n_ev,
        render_s=mosaic_s + float(np.sum([r + j for r, j, _, _ in stage_s])),
        total_s=total,
        mosaic_s=mosaic_s,
        frame_ms={
            name: float(np.median([st[i] for st in stage_s]) * 1000)
            for i, name in enumerate(("render", "jpeg", "write", "gt"))
        },
        paths=tuple(final),
    )


def label_instances(labels: np.ndarray) -> tuple[np.ndarray, Instances]:
    """The plant numbers present in a label image (ascending) and their masks as Instances."""
    slices = ndimage.find_objects(labels)
    numbers = np.array([n + 1 for n, sl in enumerate(slices) if sl is not None], np.int64)
    if len(numbers) == 0:
        return numbers, Instances.empty(labels.shape)
    masks = [labels[slices[n - 1]] == n for n in numbers]
    origins = [(slices[n - 1][1].start, slices[n - 1][0].start) for n in numbers]
    return numbers, Instances.from_crops(masks, origins, labels.shape)


def _plants_table(
    field: Field, spray: spr.SprayLog, seen: np.ndarray, first: np.ndarray, last: np.ndarray
) -> pl.DataFrame:
    rows = []
    for k, p in enumerate(field.plants):
        if seen[p.number] == 0:
            continue
        lengths = np.array([lf.length_mm for lf in p.leaves])
        widths = np.array([lf.width_mm for lf in p.leaves])
        rows.append(
            {
                "plant_id": 1000 + p.number,
                **({} if p.key is None else {"plant_key": p.key}),
                "row": p.row,
                "along_m": float(field.centroid[k, 0]),
                "across_m": float(field.centroid[k, 1]),
                "stem_along_m": p.along_m,
                "stem_across_m": p.across_m,
                "area_cm2": float(field.area_cm2[k]),
                "leaf_count": len(p.leaves),
                "leaf_length_mm": float(lengths.mean()),
                "max_leaf_length_mm": float(lengths.max()),
                "leaf_width_mm": float(widths.mean()),
                "orientation_deg": p.orientation_deg,
                "curl_rad": float(np.mean([abs(lf.curl) for lf in p.leaves])),
                "ruffle": float(np.mean([lf.ruffle for lf in p.leaves])),
                "times_sprayed": int(spray.times_sprayed[k]),
                "passed_nozzle": bool(spray.passed[k]),
                "spray_fault": str(spray.fault[k]),
                "seen_frames": int(seen[p.number]),
                "first_frame": int(first[p.number]),
                "last_frame": int(last[p.number]),
            }
        )
    keys = {"plant_key": pl.Int64} if rows and "plant_key" in rows[0] else {}
    return pl.DataFrame(rows, schema_overrides={"plant_id": pl.Int64, "row": pl.Int8, **keys})


def weeds_table(field: Field, seen: np.ndarray, first: np.ndarray, last: np.ndarray) -> pl.DataFrame:
    """One row per weed, volunteer or neighbouring bed's plant seen (``gt_weeds.parquet``)."""
    p = len(field.plants)
    rows = []
    for k, wd in enumerate(field.weeds):
        if seen[wd.number] == 0:
            continue
        rows.append(
            {
                "weed_id": WEED_ID0 + wd.number - p,
                **({} if wd.key is None else {"weed_key": wd.key}),
                "kind": wd.kind,
                "zone": wd.zone,
                "along_m": float(field.weed_centroid[k, 0]),
                "across_m": float(field.weed_centroid[k, 1]),
                "area_cm2": float(field.weed_area_cm2[k]),
                "seen_frames": int(seen[wd.number]),
                "first_frame": int(first[wd.number]),
                "last_frame": int(last[wd.number]),
            }
        )
    schema = {
        "weed_id": pl.Int64,
        **({"weed_key": pl.Int64} if rows and "weed_key" in rows[0] else {}),
        "kind": pl.Utf8,
        "zone": pl.Utf8,
        "along_m": pl.Float64,
        "across_m": pl.Float64,
        "area_cm2": pl.Float64,
        "seen_frames": pl.Int64,
        "first_frame": pl.Int64,
        "last_frame": pl.Int64,
    }
    return pl.DataFrame(rows, schema=schema)


def _scene(cfg: SimConfig, traj: Trajectory, field: Field, drive_name: str) -> dict:
    g_m = GSD_MM / 1000.0
    f = CAMERA_HEIGHT_M / g_m
    gaps = np.flatnonzero(np.diff(traj.sched) > 1)
    return {
        "generator_version": GENERATOR_VERSION,
        "seed": cfg.seed,
        "config": dataclasses.asdict(cfg),
        "drive": drive_name,
        "frames": len(traj),
        "image_width": IMAGE_W,
        "image_height": IMAGE_H,
        "fps": FPS,
        "gsd_mm": GSD_MM,
        "camera_height_m": CAMERA_HEIGHT_M,
        "intrinsics": {"fx": f, "fy": f, "cx": CX, "cy": CY},
        "camera_offset_m": {"along": CAMERA_OFFSET_ALONG_M, "across": 0.0},
        "topics": {"image": IMAGE_TOPIC, "odometry": ODOM_TOPIC, "sprayer": SPRAY_TOPIC},
        "odometry": {
            "rate_hz": FPS * ODOM_PER_FRAME,
            "convention": "base pose in ROS axes: x = along_m, y = -across_m (left positive), yaw = yaw_rad; "
            "camera = base + rotate(yaw) * camera_offset_m; scale error, drift and jitter added",
        },
        "spray": {
            "nozzle_row_px": CY + cfg.nozzle_offset_m / g_m,
            "nozzle_offset_m": cfg.nozzle_offset_m,
            "nozzle_count": spr.NOZZLE_COUNT,
            "nozzle_width_m": spr.NOZZLE_WIDTH_M,
            "ml_per_cm2": spr.ML_PER_CM2,
            "rule": "fires when a plant's canopy centroid first crosses the nozzle line (either direction); "
            "nozzle = clip(floor((image_x - cx) * gsd_m / nozzle_width_m + nozzle_count / 2)); "
            "dose = area_cm2 * ml_per_cm2 (+-3%)",
            "fault_rate": cfg.sprayer_faults,
        },
        "motion_profile": {
            "motion": cfg.motion,
            "speed_mps": cfg.speed_mps,
            "dropped_frames": traj.dropped,
            "dropped_after_frames": [int(k) for k in gaps],
            "along_range_m": [float(traj.along.min()), float(traj.along.max())],
        },
        "bed": {"plants": len(field.plants), "stage": cfg.stage, "light": cfg.light}
        | ({"weeds": len(field.weeds), "weeds_truth": "gt_weeds.parquet, gt.txt class 2"} if field.weeds else {}),
        "projection": PROJECTION,
        "trajectory": [
            [int(t), round(float(a), 6), round(float(c), 6), round(float(y), 7)]
            for t, a, c, y in zip(traj.t_ns, traj.along, traj.across, traj.yaw, strict=True)
        ],
    }
