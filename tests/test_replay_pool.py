"""``--workers N``: frames decoded and segmented in a process pool give the outputs of one worker, byte for byte,
damaged frames warned about in the same order, a dead worker reported, Ctrl-C clean."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
import types

import numpy as np
import pytest
from readers_helpers import frame_image, jpeg
from test_readers_ros1 import corrupt_in_scan

from replay import pool
from replay.cli import main
from replay.decode import EncodedFrame, ImagePayload
from replay.drive import open_drive
from replay.pool import FramePool, WorkerError, auto_workers, resolve_workers
from replay.session import ReplayConfig, SegmenterSettings, build_config, replay_drive
from tracking.errors import ConfigError, Warnings


def _folder(path, n: int, damaged: tuple[int, ...] = ()):
    path.mkdir(parents=True)
    for k in range(n):
        data = jpeg(frame_image(k))
        (path / f"{k:06d}.jpg").write_bytes(corrupt_in_scan(data) if k in damaged else data)
    (path / f"{n:06d}.jpg").write_bytes(b"\xff\xd8 not a jpeg")  # a header that does not parse
    return path


def test_replay_with_two_workers_writes_the_same_files(sim_drive, tmp_path):
    sim = sim_drive(frames=30)
    base = dataclasses.replace(ReplayConfig(), output=dataclasses.replace(ReplayConfig().output, rrd=False))
    runs = {}
    for n in (1, 2):
        res = replay_drive(sim, tmp_path / f"w{n}", dataclasses.replace(base, workers=n), warnings=Warnings(echo=False))
        assert res.summary["workers"] == n
        runs[n] = res
    names = sorted(p.name for p in runs[1].outdir.iterdir() if p.name != "summary.json")
    assert "tracks.txt" in names and "plants.parquet" in names and "spray_log.csv" in names
    assert names == sorted(p.name for p in runs[2].outdir.iterdir() if p.name != "summary.json")
    for name in names:
        assert (runs[1].outdir / name).read_bytes() == (runs[2].outdir / name).read_bytes(), name
    one, two = (runs[n].summary for n in (1, 2))
    assert one["frames"] == two["frames"] and one["outputs"] == two["outputs"]
    assert two["time_s"]["stages"]["segment"] > 0 and two["time_s"]["stages"]["decode"] > 0


def test_masks_from_a_file_with_workers(sim_drive, tmp_path):
    """The workers only decode; the masks come from gt.txt in the main process."""
    sim = sim_drive(frames=30)
    outs = []
    for n in ("1", "2"):
        out = tmp_path / f"m{n}"
        args = ["replay", str(sim), "--out", str(out), "--quiet", "--no-rrd", "--masks-from", str(sim / "gt.txt")]
        assert main([*args, "--workers", n]) == 0
        outs.append(out)
    for name in ("tracks.txt", "observations.parquet", "spray_log.parquet"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name


def test_damaged_frames_are_warned_about_in_order(tmp_path):
    folder = _folder(tmp_path / "images", 9, damaged=(2, 6))
    w1, w2 = Warnings(echo=False), Warnings(echo=False)
    d1 = open_drive(folder, w1)
    want = [(f.index, f.image.tobytes(), f.data) for f in d1.frames()]
    d2 = open_drive(folder, w2)
    with FramePool(d2, 2, SegmenterSettings(), depth=3) as fp:
        got = [(f.index, f.image.tobytes(), f.data, inst) for f, inst, _ in fp.frames(d2.encoded())]
    assert [g[:3] for g in got] == want and [i for i, *_ in want] == [0, 1, 3, 4, 5, 7, 8]
    assert all(inst is not None for *_, inst in got)
    assert w2.messages == w1.messages and len(w1.messages) == 3
    s1, s2 = d1.stats, d2.stats
    assert (s2.frames_read, s2.frames_damaged, s2.reasons) == (s1.frames_read, s1.frames_damaged, s1.reasons)


def test_raw_images_come_back_through_the_ring(tmp_path):
    """A raw BGR payload (a sensor_msgs/Image), and a frame larger than the ring's slots (a new ring)."""
    drive = open_drive(_folder(tmp_path / "images", 1), Warnings(echo=False))
    small, big = frame_image(0), np.tile(frame_image(1), (2, 1, 1))
    encs = [
        EncodedFrame(
            k, k, "cam", "x", None, ImagePayload(img.tobytes(), ("bgr8", *img.shape[:2], img.shape[1] * 3, False))
        )
        for k, img in enumerate((small, big, small))
    ]
    with FramePool(drive, 2, None, depth=2) as fp:
        got = list(fp.frames(iter(encs)))
        assert len(fp._rings) == 2
    assert [f.index for f, _, _ in got] == [0, 1, 2] and all(inst is None for _, inst, _ in got)
    for (f, _, _), img in zip(got, (small, big, small), strict=True):
        assert np.array_equal(f.image, img) and f.data is None


def test_a_dead_worker_is_reported_not_hung(tmp_path):
    folder = _folder(tmp_path / "images", 40)
    drive = open_drive(folder, Warnings(echo=False))
    with FramePool(drive, 2, SegmenterSettings(), depth=2) as fp:
        frames = fp.frames(drive.encoded())
        next(frames)
        for pid in fp.pids():
            os.kill(pid, signal.SIGKILL)
        with pytest.raises(WorkerError, match=r"images.*topic images: a worker process died while decoding frame"):
            for _ in frames:
                pass


def _workers_of(psutil, pid: int) -> list:
    """The child processes of ``pid`` but multiprocessing's resource tracker; one that exits meanwhile is left out."""
    out = []
    try:
        kids = psutil.Process(pid).children()
    except psutil.Error:
        return out
    for c in kids:
        try:
            if "resource_tracker" not in " ".join(c.cmdline()):
                out.append(c)
        except psutil.Error:  # exited (a zombie) between the listing and the look
            pass
    return out


def test_ctrl_c_stops_the_workers(sim_drive, tmp_path):
    psutil = pytest.importorskip("psutil")
    sim = sim_drive(frames=40)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "replay.cli", "replay", str(sim), "--out", str(out), "--quiet", "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    children: list = []
    while proc.poll() is None and time.monotonic() < deadline:
        children = _workers_of(psutil, proc.pid)
        if len(children) >= 2 and list(tmp_path.glob("out.tmp-*/*")):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the replay finished before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err and "leaked" not in err
    assert list(tmp_path.iterdir()) == []
    _, alive = psutil.wait_procs(children, timeout=10)
    assert alive == []


def test_workers_setting(monkeypatch, capsys):
    assert [auto_workers(c) for c in (1, 2, 3, 4, 8, 16)] == [1, 1, 2, 3, 4, 4]
    assert build_config(cli={"workers": 3}).workers == 3 and ReplayConfig().workers == "auto"
    with pytest.raises(ConfigError, match="workers"):
        build_config(cli={"workers": 0})
    with pytest.raises(ConfigError, match="workers"):
        build_config(cli={"workers": "many"})
    with pytest.raises(SystemExit) as stop:
        main(["replay", "x", "--out", "y", "--workers", "0"])
    assert stop.value.code == 2
    assert "--workers: expected auto or a number >= 1, got 0" in capsys.readouterr().err
    notes: list[str] = []
    monkeypatch.setattr(pool.mp, "current_process", lambda: types.SimpleNamespace(daemon=True))
    assert resolve_workers(3, notes.append) == 1 and "daemonic" in notes[0]


def test_the_onnx_segmenter_is_built_in_the_workers(tmp_path):
    pytest.importorskip("onnx")
    from test_seg_onnx import _model, _protos, _rows

    from tracking.segment import make_segmenter

    model = _model(tmp_path / "v8.onnx", {"output0": _rows(False).T[None].copy(), "output1": _protos()})
    drive = open_drive(_folder(tmp_path / "images", 3), Warnings(echo=False))
    seg = make_segmenter(str(model))
    with FramePool(drive, 2, SegmenterSettings(spec=str(model))) as fp:
        got = list(fp.frames(drive.encoded()))
    assert len(got) == 3
    for frame, inst, _ in got:
        want = seg(frame.image)
        assert inst is not None and len(inst) == len(want) > 0
        np.testing.assert_array_equal(inst.boxes, want.boxes)
        assert all(np.array_equal(a, b) for a, b in zip(inst.masks, want.masks, strict=True))
