"""Image folders, the KITTI MOTS / LettuceMOTS layout and the simulate OUTDIR lookup."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from readers_helpers import frame_image, jpeg

from replay.drive import open_drive
from replay.records import Selection
from tracking.errors import DriveError, Warnings


def quiet() -> Warnings:
    return Warnings(echo=False)


def _folder(path, n=6, ext=".jpg", names=None):
    path.mkdir(parents=True)
    datas = []
    for k in range(n):
        img = frame_image(k)
        name = names[k] if names else f"{k:06d}{ext}"
        if ext == ".png":
            ok, buf = cv2.imencode(".png", img)
            data = buf.tobytes()
        else:
            data = jpeg(img)
        (path / name).write_bytes(data)
        datas.append(data)
    return datas


def test_folder_with_timestamps_csv(tmp_path):
    images = tmp_path / "out" / "images"
    datas = _folder(images)
    times = [1_000 + 66_666_667 * k for k in range(6)]
    (images / "timestamps.csv").write_text("frame,t_ns\n" + "".join(f"{k},{t}\n" for k, t in enumerate(times)))
    (tmp_path / "out" / "gt.txt").write_text("")
    for path in (images, tmp_path / "out"):  # the folder itself or the OUTDIR holding it
        d = open_drive(path, quiet())
        assert d.format == "folder" and d.image_topic() == "images"
        frames = list(d.frames())
        assert [f.t_ns for f in frames] == times and [f.data for f in frames] == datas
        assert frames[2].source.endswith("000002.jpg") and frames[0].media_type == "image/jpeg"
        assert d.ground_truth() == tmp_path / "out" / "gt.txt"
    d = open_drive(images, quiet())
    assert [f.index for f in d.frames(selection=Selection(start_s=0.1, every=2))] == [2, 4]


def test_folder_fps_from_scene_and_default(tmp_path):
    images = tmp_path / "a" / "images"
    _folder(images, n=3, ext=".png")
    (tmp_path / "a" / "scene.json").write_text(json.dumps({"fps": 10}))
    d = open_drive(images, quiet())
    assert [f.t_ns for f in d.frames()] == [0, 100_000_000, 200_000_000]
    assert d.scene() == {"fps": 10}
    other = tmp_path / "b"
    _folder(other, n=2, names=["img_a.png", "img_b.png"], ext=".png")
    d = open_drive(other, quiet())
    assert [f.t_ns for f in d.frames()] == [0, round(1e9 / 15)] and d.scene() is None


def test_numeric_names_sort_numerically(tmp_path):
    folder = tmp_path / "f"
    _folder(folder, n=3, names=["2.jpg", "10.jpg", "1.jpg"])
    assert [f.source.rsplit("/", 1)[1] for f in open_drive(folder, quiet()).frames()] == ["1.jpg", "2.jpg", "10.jpg"]


def test_bad_timestamps_and_bad_images(tmp_path):
    images = tmp_path / "images"
    _folder(images, n=3)
    (images / "timestamps.csv").write_text("t,frame\n0,0\n")
    with pytest.raises(DriveError, match="header 'frame,t_ns'"):
        open_drive(images, quiet())
    (images / "timestamps.csv").write_text("frame,t_ns\n0,0\n1,5\n")
    with pytest.raises(DriveError, match="no timestamp for frame 2"):
        open_drive(images, quiet())
    (images / "timestamps.csv").unlink()
    (images / "000001.jpg").write_bytes(b"\xff\xd8\xff not really")
    w = quiet()
    d = open_drive(images, w)
    assert [f.index for f in d.frames()] == [0, 2] and d.stats.frames_damaged == 1
    assert "000001.jpg" in w.messages[0]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DriveError, match="no drive here"):
        open_drive(empty, quiet())


def test_kitti_layout(tmp_path):
    root = tmp_path / "LettuceMOTS"
    _folder(root / "images" / "0003", n=4, ext=".png")
    _folder(root / "images" / "0004", n=2, ext=".png")
    (root / "instances_txt").mkdir()
    (root / "instances_txt" / "0003.txt").write_text("")
    (root / "instances" / "0004").mkdir(parents=True)
    d = open_drive(root / "images" / "0003", quiet())
    assert d.format == "kitti" and d.ground_truth() == root / "instances_txt" / "0003.txt"
    frames = list(d.frames())
    assert len(frames) == 4 and frames[1].t_ns == round(1e9 / 15) and frames[0].media_type == "image/png"
    assert np.array_equal(frames[3].image, frame_image(3))  # PNG is lossless
    assert open_drive(root / "images" / "0004", quiet()).ground_truth() == root / "instances" / "0004"
    with pytest.raises(DriveError, match="KITTI MOTS root with 2 sequences"):
        open_drive(root, quiet())


def test_numbered_files_keep_their_numbers_across_gaps(tmp_path):
    folder = tmp_path / "gaps"
    _folder(folder, n=3, names=["000002.png", "000003.png", "000007.png"], ext=".png")
    d = open_drive(folder, quiet())
    assert [(f.index, f.t_ns) for f in d.frames()] == [(k, round(k * 1e9 / 15)) for k in (2, 3, 7)]
    assert [f.index for f in d.frames(selection=Selection(every=2))] == [2, 7]


def test_instance_pngs_read_like_the_text_format(tmp_path):
    from replay.drive import load_ground_truth
    from replay.mots import MotsWriter
    from tracking.instances import Instances

    seq = tmp_path / "instances" / "0001"
    seq.mkdir(parents=True)
    lab = np.zeros((20, 30), np.uint16)
    lab[2:6, 3:9] = 1001
    lab[10:18, 12:20] = 1004
    lab[0:2, 25:30] = 10000  # ignore region
    lab[15:19, 0:4] = 2001  # another class
    cv2.imwrite(str(seq / "000003.png"), lab)
    cv2.imwrite(str(seq / "000004.png"), np.zeros((20, 30), np.uint16))
    gt = load_ground_truth(seq)
    assert sorted(gt) == [3]
    assert gt[3].ids.tolist() == [1001, 1004]
    assert gt[3].instances.areas.tolist() == [24, 64]
    txt = tmp_path / "0001.txt"
    with MotsWriter(txt) as w:
        w.write(3, gt[3].ids, Instances.from_full_masks([lab == 1001, lab == 1004]))
    back = load_ground_truth(txt)
    for i in range(2):
        assert np.array_equal(back[3].instances.full_mask(i), gt[3].instances.full_mask(i))


def test_a_corrupt_jpeg_in_a_folder_is_a_damaged_frame_in_info_and_the_summary(tmp_path):
    """Bytes inverted inside the scan data: OpenCV would hand back a garbage frame; it is damage instead."""
    from test_readers_ros1 import corrupt_in_scan

    from replay.cli import main

    folder = tmp_path / "images"
    _folder(folder, n=5)
    (folder / "000002.jpg").write_bytes(corrupt_in_scan((folder / "000002.jpg").read_bytes()))
    w = quiet()
    d = open_drive(folder, w)
    assert [f.index for f in d.frames()] == [0, 1, 3, 4]
    assert d.stats.frames_damaged == 1 and d.stats.reasons == {"corrupt_jpeg": 1}
    out = tmp_path / "out"
    assert main(["replay", str(folder), "--out", str(out), "--quiet", "--no-rrd", "--motion", "none"]) == 0
    frames = json.loads((out / "summary.json").read_text())["frames"]
    assert frames["frames_damaged"] == 1 and frames["reasons"] == {"corrupt_jpeg": 1} and frames["frames_read"] == 4


def test_info_reports_frames_whose_headers_claim_too_much(tmp_path, capsys):
    from replay.cli import main

    folder = tmp_path / "images"
    _folder(folder, n=3)
    b = bytearray((folder / "000001.jpg").read_bytes())
    sof = b.index(b"\xff\xc0")
    b[sof + 5 : sof + 9] = (60000).to_bytes(2, "big") * 2
    (folder / "000001.jpg").write_bytes(bytes(b))
    info = open_drive(folder, quiet()).info()
    assert info["damage"]["frames_damaged"] == 1 and info["damage"]["frame_reasons"] == {"implausible_size": 1}
    assert main(["info", str(folder)]) == 0
    assert "image frames that will be skipped: implausible_size 1" in capsys.readouterr().out


def test_an_instance_png_claiming_a_huge_size_is_refused_before_decoding(tmp_path):
    from replay.readers.folder import read_instance_pngs

    folder = tmp_path / "instances" / "0001"
    folder.mkdir(parents=True)
    label = np.zeros((24, 32), np.uint16)
    label[4:10, 5:12] = 1001
    ok, buf = cv2.imencode(".png", label)
    b = bytearray(buf.tobytes())
    b[16:24] = (30000).to_bytes(4, "big") * 2  # IHDR: 30000 x 30000 (1.8 GB as uint16)
    (folder / "000000.png").write_bytes(bytes(b))
    with pytest.raises(DriveError, match="000000.png: not a usable instance PNG: image/png header claims 30000x30000"):
        read_instance_pngs(folder)
