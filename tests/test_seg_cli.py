"""``vegetrack segment`` and ``vegetrack evaluate-seg`` end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from analysis.seg_eval import coco_ap, evaluate_segmentation, load_predictions
from replay.cli import main
from replay.mots import MotsWriter, read_mots

LEAF, SOIL = (40, 170, 70), (70, 95, 120)


def _image(path: Path, plants=((60, 60, 25), (160, 150, 30))) -> Path:
    img = np.empty((240, 200, 3), np.uint8)
    img[:] = SOIL
    for x, y, r in plants:
        cv2.circle(img, (x, y), r, LEAF, -1)
    cv2.imwrite(str(path), img)
    return path


def test_single_image_writes_overlay_json_and_summary(tmp_path, capsys):
    img = _image(tmp_path / "field.png")
    out = tmp_path / "seg"
    assert main(["segment", str(img), "--out", str(out)]) == 0
    assert "field: 2 plants" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["field.json", "field.png", "summary.json"]
    rec = json.loads((out / "field.json").read_text())
    assert rec["count"] == 2 and rec["image"] == {"height": 240, "width": 200}
    areas = sorted(it["area"] for it in rec["instances"])
    assert areas[0] == pytest.approx(np.pi * 25**2, rel=0.08) and areas[1] == pytest.approx(np.pi * 30**2, rel=0.08)
    for it in rec["instances"]:
        assert len(it["box"]) == 4 and it["score"] == 1.0 and it["class"] == 1 and it["mask"]["size"] == [240, 200]
    overlay = cv2.imread(str(out / "field.png"))
    assert overlay.shape == (240, 200, 3) and not np.array_equal(overlay, cv2.imread(str(img)))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["segmenter"]["spec"] == "exg" and summary["frames"] == 1


def test_existing_output_needs_force_and_bad_input_is_one_line(tmp_path):
    img = _image(tmp_path / "a.png")
    out = tmp_path / "seg"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    cmd = [sys.executable, "-m", "replay.cli", "segment", str(img), "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 2 and "--force" in proc.stderr and proc.stderr.count("\n") == 1
    assert (out / "keep.txt").read_text() == "mine"
    # not a vegetrack output: --force does not delete it either
    assert main(["segment", str(img), "--out", str(out), "--force"]) == 2
    assert (out / "keep.txt").exists()
    out2 = tmp_path / "seg2"
    assert main(["segment", str(img), "--out", str(out2)]) == 0
    assert main(["segment", str(img), "--out", str(out2), "--force"]) == 0  # its own output: replaced
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"\xff\xd8 not really")
    proc = subprocess.run(
        [sys.executable, "-m", "replay.cli", "segment", str(bad), "--out", str(tmp_path / "o3")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and "broken.jpg" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "o3").exists()
    assert main(["segment", str(tmp_path / "missing"), "--out", str(tmp_path / "o4")]) == 2
    assert main(["segment", str(img), "--out", str(tmp_path / "o5"), "--segmenter", "nope"]) == 2


def test_config_file_sets_the_segmenter(tmp_path):
    img = _image(tmp_path / "a.png")
    cfg = tmp_path / "vt.toml"
    cfg.write_text('[segmenter]\nspec = "exg"\n[segmenter.exg]\nindex = "cive"\nmin_area_px = 10\n')
    out = tmp_path / "seg"
    assert main(["segment", str(img), "--out", str(out), "--config", str(cfg), "--quiet"]) == 0
    conf = json.loads((out / "summary.json").read_text())["segmenter"]["config"]
    assert conf["index"] == "cive" and conf["min_area_px"] == 10
    cfg.write_text("[segmenter.exg]\nbogus = 1\n")
    assert main(["segment", str(img), "--out", str(tmp_path / "o2"), "--config", str(cfg)]) == 2


def test_folder_of_images(tmp_path, capsys):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for k in range(3):
        _image(folder / f"{k:06d}.png", plants=[(50 + 40 * k, 60, 20)] * 1 + [(100, 180, 25)])
    out = tmp_path / "seg"
    assert main(["segment", str(folder), "--out", str(out)]) == 0
    assert capsys.readouterr().out.count("2 plants") == 3
    assert len(list(out.glob("*.json"))) == 4


def test_drive_segment_then_evaluate_seg(sim_drive, tmp_path, capsys):
    sim = sim_drive(frames=40)
    out = tmp_path / "seg"
    assert main(["segment", str(sim), "--out", str(out), "--every", "10", "--quiet"]) == 0
    pred, frames = load_predictions(out)
    assert frames == [0, 10, 20, 30]
    capsys.readouterr()
    assert main(["evaluate-seg", "--gt", str(sim / "gt.txt"), "--pred", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["frames"] == 4 and res["AP50"] > 0.9
    # the same numbers in memory
    gt = {f: m.instances for f, m in read_mots(sim / "gt.txt").items()}
    mem = coco_ap({f: gt[f] for f in frames}, pred, frames)
    assert mem["AP"] == pytest.approx(res["AP"]) and mem["AP75"] == pytest.approx(res["AP75"])
    # a KITTI MOTS prediction file: the ground truth itself scores 1
    mots = tmp_path / "pred.txt"
    with MotsWriter(mots) as w:
        for f, v in list(gt.items())[:6]:
            w.write(f, np.arange(1, len(v) + 1), v)
    res = evaluate_segmentation(mots, mots)
    assert res["AP"] == pytest.approx(1.0) and res["frames"] == 6
    assert main(["evaluate-seg", "--gt", str(sim / "gt.txt"), "--pred", str(tmp_path / "nothing")]) == 2
    (tmp_path / "empty").mkdir()
    assert main(["evaluate-seg", "--gt", str(sim / "gt.txt"), "--pred", str(tmp_path / "empty")]) == 2


def test_segment_with_an_onnx_model(tmp_path, capsys):
    pytest.importorskip("onnx")
    from test_seg_onnx import _model, _protos, _rows

    model = _model(tmp_path / "stub.onnx", {"output0": _rows(False).T[None].copy(), "output1": _protos()})
    img = tmp_path / "a.png"
    cv2.imwrite(str(img), np.zeros((128, 64, 3), np.uint8))
    out = tmp_path / "seg"
    assert main(["segment", str(img), "--out", str(out), "--segmenter", str(model)]) == 0
    rec = json.loads((out / "a.json").read_text())
    assert sorted(it["score"] for it in rec["instances"]) == pytest.approx([0.6, 0.7, 0.9])
    assert json.loads((out / "summary.json").read_text())["segmenter"]["name"] == "onnx:stub.onnx"
