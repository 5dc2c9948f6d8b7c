"""Shared fixtures. ``sim_drive``: simulated drives, rendered once per argument set per test session."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from replay.simulate import SimConfig, simulate


@pytest.fixture(scope="session")
def sim_drive(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """Factory: ``sim_drive(stage="rosette", motion="forward", frames=40, fmt="mcap", seed=1, **kw) -> OUTDIR``.

    ``kw`` are further :class:`SimConfig` fields (weeds, light, sprayer_faults, ...); ``realism`` defaults
    to ``"clean"`` here (the tests were written against clean drives), ask ``realism="field"`` for the
    realistic profile. OUTDIR holds the
    drive, ``gt.txt``, ``gt_plants.parquet`` and ``scene.json``. Treat it as read-only: it is shared.
    """
    root = tmp_path_factory.mktemp("sim_drives")
    cache: dict[tuple, Path] = {}

    def make(
        stage: str = "rosette", motion: str = "forward", frames: int = 40, fmt: str = "mcap", seed: int = 1, **kw
    ) -> Path:
        kw.setdefault("realism", "clean")
        key = (stage, motion, frames, fmt, seed, tuple(sorted(kw.items())))
        if key not in cache:
            cfg = SimConfig(stage=stage, motion=motion, frames=frames, seed=seed, format=fmt, **kw)
            out = root / f"{len(cache):03d}-{stage}-{motion}-{frames}-{fmt}-{seed}"
            simulate(out, cfg)
            cache[key] = out
        return cache[key]

    return make
