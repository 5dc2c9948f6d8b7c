"""analysis.evaluate equals TrackEval's own KittiMOTS file-based path; spray metrics on a hand-made case."""

import json

import numpy as np
import pytest

from analysis.evaluate import HOTA_KEYS, evaluate_frames, evaluate_tracks
from replay.cli import main
from replay.mots import MotsWriter
from tracking.instances import Instances

H, W = 60, 80


def _inst(boxes):
    masks = []
    for x0, y0, x1, y1 in boxes:
        m = np.zeros((H, W), bool)
        m[y0:y1, x0:x1] = True
        masks.append(m)
    return Instances.from_full_masks(masks) if masks else Instances.empty((H, W))


def _case():
    """GT: plants 1001, 1002, 1003 over 8 frames. Tracks: an ID switch on 1002, a miss, a false positive,
    a shrunken mask (lower IoU) and one ID that covers two plants."""
    gt, pred = {}, {}
    for t in range(8):
        g_ids, g_boxes = [1001, 1002], [(2 + t, 5, 20 + t, 20), (40, 10 + t, 55, 25 + t)]
        if t >= 3:
            g_ids.append(1003)
            g_boxes.append((10, 35, 30, 55))
        gt[t] = (np.asarray(g_ids), _inst(g_boxes))
        p_ids, p_boxes = [], []
        if t not in (4, 7):  # missed twice
            p_ids.append(1)
            p_boxes.append((2 + t, 5, 20 + t, 19 if t % 2 else 20))
        p_ids.append(2 if t < 5 else 3)  # ID switch on plant 1002
        p_boxes.append((40, 10 + t, 55, 25 + t))
        if t >= 3:
            p_ids.append(1 if t == 7 else 4)  # ... and ID 1 wrongly covers plant 1003 at the end
            p_boxes.append((10, 35, 30, 55))
        if t == 6:
            p_ids.append(9)  # a false positive
            p_boxes.append((65, 40, 75, 50))
        pred[t] = (np.asarray(p_ids), _inst(p_boxes))
    return gt, pred


def _write(path, frames):
    with MotsWriter(path) as w:
        for t, (ids, inst) in sorted(frames.items()):
            w.write(t, ids, inst)


def _trackeval_file_path(tmp_path, gt_file, pred_file, n):
    import trackeval

    gt_dir = tmp_path / "te_gt"
    (gt_dir / "label_02").mkdir(parents=True)
    (gt_dir / "label_02" / "0000.txt").write_text(gt_file.read_text())
    tr_dir = tmp_path / "te_trackers" / "ours" / "data"
    tr_dir.mkdir(parents=True)
    (tr_dir / "0000.txt").write_text(pred_file.read_text())
    ev = trackeval.Evaluator(
        {
            "USE_PARALLEL": False,
            "PRINT_RESULTS": False,
            "PRINT_CONFIG": False,
            "TIME_PROGRESS": False,
            "DISPLAY_LESS_PROGRESS": True,
            "OUTPUT_SUMMARY": False,
            "OUTPUT_DETAILED": False,
            "PLOT_CURVES": False,
        }
    )
    ds = trackeval.datasets.KittiMOTS(
        {
            "GT_FOLDER": str(gt_dir),
            "TRACKERS_FOLDER": str(tmp_path / "te_trackers"),
            "CLASSES_TO_EVAL": ["car"],
            "SEQ_INFO": {"0000": n},
            "PRINT_CONFIG": False,
            "OUTPUT_FOLDER": str(tmp_path / "te_out"),
        }
    )
    metrics = [trackeval.metrics.HOTA(), trackeval.metrics.CLEAR(), trackeval.metrics.Identity()]
    res, _ = ev.evaluate([ds], metrics)
    return res["KittiMOTS"]["ours"]["0000"]["car"]


def test_equals_trackeval_kitti_mots_file_path(tmp_path):
    gt, pred = _case()
    gt_file, pred_file = tmp_path / "gt.txt", tmp_path / "tracks.txt"
    _write(gt_file, gt)
    _write(pred_file, pred)
    ours = evaluate_tracks(gt_file, pred_file)
    ref = _trackeval_file_path(tmp_path, gt_file, pred_file, ours["frames"])
    for k in HOTA_KEYS:
        assert ours[k] == pytest.approx(100 * np.mean(ref["HOTA"][k]), abs=1e-9), k
    assert ours["MOTA"] == pytest.approx(100 * ref["CLEAR"]["MOTA"], abs=1e-9)
    assert ours["IDF1"] == pytest.approx(100 * ref["Identity"]["IDF1"], abs=1e-9)
    assert ours["IDSW"] == ref["CLEAR"]["IDSW"] >= 1
    assert 0 < ours["HOTA"] < 100
    mem = evaluate_frames(gt, pred)
    assert {k: mem[k] for k in HOTA_KEYS} == {k: ours[k] for k in HOTA_KEYS}


def test_equals_trackeval_with_an_ignore_region(tmp_path):
    gt, pred = _case()
    gt_file, pred_file = tmp_path / "gt.txt", tmp_path / "tracks.txt"
    _write(gt_file, gt)
    with MotsWriter(tmp_path / "ignore.txt") as w:  # a KITTI class-10 region over the false positive
        w.write(6, np.asarray([10000]), _inst([(62, 38, 78, 52)]), class_id=10)
    gt_file.write_text(gt_file.read_text() + (tmp_path / "ignore.txt").read_text())
    _write(pred_file, pred)
    ours = evaluate_tracks(gt_file, pred_file)
    ref = _trackeval_file_path(tmp_path, gt_file, pred_file, ours["frames"])
    for k in HOTA_KEYS:
        assert ours[k] == pytest.approx(100 * np.mean(ref["HOTA"][k]), abs=1e-9), k
    assert ours["CLR_FP"] == ref["CLEAR"]["CLR_FP"] == 0  # the only false positive lies in the ignore region
    assert ours["spray"]["gt_plants"] == 3


def test_spray_metrics():
    gt, pred = _case()
    sp = evaluate_frames(gt, pred)["spray"]
    assert sp["gt_plants"] == 3
    # 1001 -> {1}; 1002 -> {2, 3}; 1003 -> {4, 1}
    assert sp["ids_per_gt_plant"] == {1: 1, 2: 2}
    assert sp["gt_plants_with_several_ids"] == 2
    assert sp["ids_covering_several_plants"] == 1  # ID 1
    assert sp["pred_ids"] == 5


def test_perfect_tracks_score_100():
    gt, _ = _case()
    res = evaluate_frames(gt, gt)
    assert res["HOTA"] == pytest.approx(100) and res["IDSW"] == 0
    assert res["spray"]["ids_per_gt_plant"] == {1: 3}


def test_evaluate_command(tmp_path, capsys):
    gt, pred = _case()
    _write(tmp_path / "gt.txt", gt)
    _write(tmp_path / "tracks.txt", pred)
    assert main(["evaluate", "--gt", str(tmp_path / "gt.txt"), "--pred", str(tmp_path / "tracks.txt"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["HOTA"] == pytest.approx(evaluate_tracks(tmp_path / "gt.txt", tmp_path / "tracks.txt")["HOTA"])
    assert main(["evaluate", "--gt", str(tmp_path / "gt.txt"), "--pred", str(tmp_path / "tracks.txt")]) == 0
    assert "HOTA=" in capsys.readouterr().out
    (tmp_path / "bad.txt").write_text("0 1 1 60 80\n")
    assert main(["evaluate", "--gt", str(tmp_path / "gt.txt"), "--pred", str(tmp_path / "bad.txt")]) == 2
    assert main(["evaluate", "--gt", str(tmp_path / "nope.txt"), "--pred", str(tmp_path / "tracks.txt")]) == 2
