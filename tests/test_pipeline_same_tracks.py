"""`vegetrack track` and `vegetrack replay` run the one pipeline (replay.pipeline.build): the same tracks.txt,
byte for byte, on a simulated drive and on an image folder, with and without --masks-from."""

from __future__ import annotations

import pytest

from replay.cli import main

DRIVES = {"mcap": {"frames": 40}, "folder": {"frames": 12, "fmt": "folder", "seed": 4}}  # drives other tests use


@pytest.mark.parametrize("fmt", ["mcap", "folder"])
@pytest.mark.parametrize("masks", [True, pytest.param(False, marks=pytest.mark.slow)])
def test_track_and_replay_write_the_same_tracks(fmt, masks, sim_drive, tmp_path):
    sim = sim_drive(**DRIVES[fmt])
    flags = ["--quiet", "--end", "1.3", *(["--masks-from", str(sim / "gt.txt")] if masks else [])]
    assert main(["track", str(sim), "--out", str(tmp_path / "t"), *flags]) == 0
    assert main(["replay", str(sim), "--out", str(tmp_path / "r"), "--no-rrd", *flags]) == 0
    tracks = (tmp_path / "t" / "tracks.txt").read_bytes()
    assert tracks.count(b"\n") > 30  # plants in most frames
    assert tracks == (tmp_path / "r" / "tracks.txt").read_bytes()


def test_track_uses_the_drives_geometry(sim_drive, tmp_path):
    """A GSD from the flags scales the field map for both commands alike (track used to keep the default)."""
    sim = sim_drive(frames=40)
    flags = ["--masks-from", str(sim / "gt.txt"), "--end", "1.3", "--quiet"]
    runs = {}
    for gsd in ("1.4", "3.0"):
        assert main(["track", str(sim), "--out", str(tmp_path / f"t{gsd}"), "--gsd-mm", gsd, *flags]) == 0
        assert main(["replay", str(sim), "--out", str(tmp_path / f"r{gsd}"), "--no-rrd", "--gsd-mm", gsd, *flags]) == 0
        runs[gsd] = (tmp_path / f"t{gsd}" / "tracks.txt").read_bytes()
        assert runs[gsd] == (tmp_path / f"r{gsd}" / "tracks.txt").read_bytes()
    import polars as pl

    # the field map works in the given scale: the same plants' image offsets are 3.0/1.4 times the metres
    spans = {g: pl.read_parquet(tmp_path / f"r{g}" / "observations.parquet")["across_m"] for g in runs}
    span = {g: float(v.max() - v.min()) for g, v in spans.items()}
    assert span["3.0"] / span["1.4"] == pytest.approx(3.0 / 1.4, rel=0.05)
