"""``vegetrack segment INPUT --out DIR [--segmenter exg|PATH.onnx] [--config FILE.toml] [--force]``.

INPUT is one image, a folder of images, or a drive (anything :func:`replay.drive.open_drive` opens).
Per frame, DIR gets ``<name>.png`` (the image with tinted masks, boxes and the count) and
``<name>.json`` (the instances: box, score, class, area and the mask as COCO RLE); ``<name>`` is the
image's stem for one image, else the six-digit frame number. ``summary.json`` holds the segmenter, its
config and the counts. The count per frame is printed. DIR appears whole at the end, or not at all.

``--config`` reads the ``[segmenter]`` table of a replay config file (``spec``, ``[segmenter.exg]``,
``[segmenter.onnx]``); other tables are for other commands and are ignored here.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tracking.errors import ConfigError, DecodeError, InputError, OutputError

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from replay.commands.selection import add_selection_arguments

    parser.add_argument("input", metavar="INPUT", help="an image, a folder of images, or a drive")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (must not exist, see --force)")
    parser.add_argument(
        "--segmenter", default=None, metavar="exg|PATH.onnx", help="segmenter (default: the config's, else exg)"
    )
    parser.add_argument("--config", default=None, metavar="FILE.toml", help="replay config; its [segmenter] table")
    parser.add_argument("--force", action="store_true", help="replace an existing vegetrack output folder")
    parser.add_argument("--quiet", action="store_true", help="do not print the count per frame")
    add_selection_arguments(parser)


def segmenter_from(spec: str | None, config_path: str | None) -> tuple[Any, dict[str, Any]]:
    """The segmenter of ``--segmenter``/``--config`` (built as the pipeline builds it) and its settings."""
    import dataclasses

    from replay.pipeline import make_segmenter_from
    from replay.session import SegmenterSettings
    from tracking.overlay import load_toml, override, to_dict

    settings = SegmenterSettings()
    if config_path is not None:
        table = load_toml(config_path).get("segmenter", {})
        if not isinstance(table, dict):
            raise ConfigError(f"{config_path}: [segmenter] must be a table")
        settings = override(settings, table, f"{config_path}: [segmenter]")
    if spec:
        settings = dataclasses.replace(settings, spec=spec)
    seg = make_segmenter_from(settings)
    config = settings.onnx if settings.spec.lower().endswith(".onnx") else settings.exg
    return seg, {"spec": settings.spec, "name": seg.name, "config": to_dict(config)}


def _frames(path: Path, args: argparse.Namespace) -> Iterator[tuple[str, int, int | None, np.ndarray]]:
    """(name, frame index, t_ns, BGR image) of every selected frame of INPUT."""
    if path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES:
        from replay.decode import decode_compressed, media_type_of

        raw = path.read_bytes()
        image: np.ndarray | None
        if media_type_of(raw) is not None:  # JPEG/PNG/WebP: header checked, JPEG decoded strictly
            try:
                image = decode_compressed(raw).bgr
            except DecodeError as e:
                raise DecodeError(f"{path}: {e}") from e
        else:
            data = np.frombuffer(raw, np.uint8)
            image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
        if image is None:
            raise DecodeError(f"{path}: not a readable image")
        yield path.stem, 0, None, image
        return
    from replay.commands.selection import selection_from_args
    from replay.drive import open_drive
    from tracking.errors import Warnings

    drive = open_drive(path, Warnings())
    for frame in drive.frames(args.topic, selection_from_args(args)):
        yield f"{frame.index:06d}", frame.index, frame.t_ns, frame.image


def run(args: argparse.Namespace) -> int:
    from replay.mots import encode_rles
    from replay.sinks.outdir import OutputDir
    from replay.sinks.summary import plain

    src = Path(args.input)
    if not src.exists():
        raise InputError(f"{src}: no such file or folder")
    seg, settings = segmenter_from(args.segmenter, args.config)
    out = Path(args.out)
    if out.resolve() == src.resolve() or src.resolve() in out.resolve().parents:
        raise OutputError(f"{out}: the output folder must not be inside the input {src}")
    counts: list[int] = []
    times: list[float] = []
    with OutputDir(out, args.force) as tmp:
        for name, index, t_ns, image in _frames(src, args):
            t0 = time.perf_counter()
            inst = seg(image)
            times.append((time.perf_counter() - t0) * 1000.0)
            counts.append(len(inst))
            h, w = inst.image_shape
            rles = encode_rles(inst)
            record = {
                "frame": index,
                "name": name,
                "t_ns": t_ns,
                "image": {"height": inst.image_shape[0], "width": inst.image_shape[1]},
                "segmenter": settings["name"],
                "count": len(inst),
                "instances": [
                    {
                        "id": i + 1,
                        "box": [round(float(v), 2) for v in inst.boxes[i]],
                        "score": round(float(inst.scores[i]), 5),
                        "class": int(inst.classes[i]),
                        "area": int(inst.masks[i].sum()),
                        "mask": {"size": [h, w], "counts": rles[i]},
                    }
                    for i in range(len(inst))
                ],
            }
            (tmp / f"{name}.json").write_text(json.dumps(record) + "\n", encoding="utf-8")
            if not cv2.imwrite(str(tmp / f"{name}.png"), overlay(image, inst)):
                raise OutputError(f"{tmp / (name + '.png')}: cannot write the overlay")
            if not args.quiet:
                print(f"{name}: {len(inst)} plants")
        if not counts:
            raise InputError(f"{src}: no frames selected")
        summary = {
            "command": "segment",
            "input": str(src.resolve()),
            "segmenter": settings,
            "frames": len(counts),
            "plants_per_frame": {"mean": float(np.mean(counts)), "min": min(counts), "max": max(counts)},
            "segment_ms": {"median": float(np.median(times)), "mean": float(np.mean(times))},
        }
        (tmp / "summary.json").write_text(json.dumps(plain(summary), indent=2) + "\n", encoding="utf-8")
    print(f"{len(counts)} frame(s), {np.mean(counts):.1f} plants per frame, median {np.median(times):.1f} ms; in {out}")
    return 0


def overlay(image: np.ndarray, inst: Any) -> np.ndarray:
    """The image with each instance's mask tinted, its box drawn, and the count written top-left."""
    out = image.copy()
    rng = np.random.default_rng(12345)
    colours = rng.integers(64, 256, (max(len(inst), 1), 3))
    for i in range(len(inst)):
        x0, y0 = (int(v) for v in inst.origins[i])
        m = inst.masks[i]
        view = out[y0 : y0 + m.shape[0], x0 : x0 + m.shape[1]]
        view[m] = (0.45 * view[m] + 0.55 * colours[i]).astype(np.uint8)
        bx = inst.boxes[i]
        cv2.rectangle(out, (int(bx[0]), int(bx[1])), (int(bx[2]) - 1, int(bx[3]) - 1), (0, 255, 255), 1)
    text = f"{len(inst)} plants"
    scale = max(0.5, image.shape[1] / 800)
    cv2.putText(out, text, (8, int(30 * scale)), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(out, text, (8, int(30 * scale)), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return out
