"""analysis.seg_same: the bit-for-bit comparison of two trees' segmenters."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.seg_same import main, same
from analysis.seg_steps import main as steps_main
from tracking.instances import Instances


def _inst(dx: int = 0, flip: bool = False) -> Instances:
    m = np.zeros((4, 5), bool)
    m[1:3, 1:4] = True
    m[0, 0] = True
    m[3, 4] = not flip
    return Instances.from_crops([m], [(2 + dx, 3)], (20, 20))


def test_same_sees_any_difference() -> None:
    assert same(_inst(), _inst())
    assert not same(_inst(), _inst(dx=1))  # origin
    assert not same(_inst(), _inst(flip=True))  # one pixel, and the tightened box with it
    assert not same(_inst(), Instances.empty((20, 20)))


def test_bad_tree_is_one_line_and_exit_2(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no tracking/segment/exg.py" in err[0]


def test_steps_bad_input_is_exit_2(tmp_path: Path) -> None:
    assert steps_main([str(tmp_path), "--drives", str(tmp_path)]) == 2
