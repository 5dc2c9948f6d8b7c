"""The end of a replay in less memory: the tracker gone before the offline pass, polars' allocator told to give
freed pages back."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import weakref
from pathlib import Path
from typing import Any

import replay.pipeline
import replay.session
from replay.allocator import POLARS_MALLOC_CONF
from replay.session import ReplayConfig, replay_drive
from tracking.errors import Warnings

ROOT = Path(__file__).resolve().parents[1]


def test_tracker_and_pipeline_are_freed_before_finalize(sim_drive, tmp_path, monkeypatch):
    sim = sim_drive(frames=12)
    refs: list[weakref.ref] = []
    alive: list[bool] = []
    build, finalize = replay.pipeline.build, replay.session.finalize_outputs

    def recording_build(*a: Any, **k: Any) -> Any:
        pipe = build(*a, **k)
        refs.extend([weakref.ref(pipe), weakref.ref(pipe.tracker)])
        return pipe

    def checking_finalize(*a: Any, **k: Any) -> Any:
        alive.extend(r() is not None for r in refs)
        return finalize(*a, **k)

    monkeypatch.setattr(replay.pipeline, "build", recording_build)
    monkeypatch.setattr(replay.session, "finalize_outputs", checking_finalize)
    base = ReplayConfig()
    cfg = dataclasses.replace(base, output=dataclasses.replace(base.output, rrd=False))
    res = replay_drive(sim, tmp_path / "out", cfg, masks=sim / "gt.txt", warnings=Warnings(echo=False))
    assert alive == [False, False]  # the pipeline and its tracker were collected when the offline pass began
    assert (res.outdir / "plants.parquet").is_file() and res.summary["finalize"]["tracks"] > 0


def _conf_after_tune(pre_import_polars: bool) -> str:
    """``_RJEM_MALLOC_CONF`` once polars is loaded, with ``tune_malloc`` called before or after that."""
    code = ("import polars\n" if pre_import_polars else "") + (
        "import os\nfrom replay.allocator import tune_malloc\ntune_malloc()\nimport polars\n"
        "print(os.environ.get('_RJEM_MALLOC_CONF', '-'))"
    )
    env = {k: v for k, v in os.environ.items() if k != "_RJEM_MALLOC_CONF"}
    env["PYTHONPATH"] = str(ROOT)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, cwd=ROOT)
    return out.stdout.strip()


def test_tune_malloc_sets_polars_allocator_only_before_polars_loads():
    # polars adds its own decay settings in front; jemalloc takes the last of each option: ours
    assert _conf_after_tune(False).endswith("," + POLARS_MALLOC_CONF)
    assert POLARS_MALLOC_CONF not in _conf_after_tune(True)  # too late to matter: left alone
