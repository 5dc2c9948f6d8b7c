"""`vegetrack track` and `vegetrack replay` run the one pipeline (replay.pipeline.build): the same tracks.txt,
byte for byte, on a simulated drive and on an image folder, with and without --masks-from."""

from __future__ import annotations

import pytest

from replay.cli import main


@pytest.mark.parametrize("fmt", ["mcap", "folder"])
@pytest.mark.parametrize("masks", [False, True])
def test_track_and_replay_write_the_same_tracks(fmt, masks, sim_drive, tmp_path):
    sim = sim_drive(frames=30, fmt=fmt, seed=4)
    flags = ["--masks-from", str(sim / "gt.txt")] if masks else []
    assert main(["track", str(sim), "--out", str(tmp_path / "t"), "--quiet", *flags]) == 0
    assert main(["replay", str(sim), "--out", str(tmp_path / "r"), "--quiet", "--no-rrd", *flags]) == 0
    tracks = (tmp_path / "t" / "tracks.txt").read_bytes()
    assert tracks.count(b"\n") > 30  # plants in most frames
    assert tracks == (tmp_path / "r" / "tracks.txt").read_bytes()


def test_track_uses_the_drives_geometry(sim_drive, tmp_path):
    """--gsd-mm moves the field map's scale for both commands alike (track used to keep the default)."""
    sim = sim_drive(frames=30, seed=4)
    flags = ["--masks-from", str(sim / "gt.txt"), "--set", "gsd_mm=3.0", "--quiet"]
    assert main(["track", str(sim), "--out", str(tmp_path / "t"), *flags]) == 0
    assert main(["replay", str(sim), "--out", str(tmp_path / "r"), "--no-rrd", *flags]) == 0
    assert (tmp_path / "t" / "tracks.txt").read_bytes() == (tmp_path / "r" / "tracks.txt").read_bytes()
