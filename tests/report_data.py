"""Shared inputs of the report tests: one simulated pass replayed and audited, and a synthetic comparison.

Import the fixtures into a test module (``from report_data import report_pass, report_compare``); both are
session-scoped and read-only.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from analysis.bench_report import synthetic_growth
from replay.cli import main


@pytest.fixture(scope="session")
def report_pass(sim_drive: Callable[..., Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``vegetrack simulate D --frames 40`` (sprayer faults on), ``replay D --out R``, ``audit R --gt D``."""
    drive = sim_drive(frames=40, sprayer_faults=0.1)
    out = tmp_path_factory.mktemp("report_pass") / "R"
    assert main(["replay", str(drive), "--out", str(out), "--no-rrd", "--quiet"]) == 0
    assert main(["audit", str(out), "--gt", str(drive)]) == 0
    return out


@pytest.fixture(scope="session")
def report_compare(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A compare output folder: growth.parquet for 40 plants on three dates (some missing, some new)."""
    out = tmp_path_factory.mktemp("report_compare") / "C"
    synthetic_growth(out, n_plants=40, seed=3)
    return out
