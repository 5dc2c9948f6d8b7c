"""Config validation: annotations checked by the overlay, range checks named by key, one line + exit 2 on the CLI."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import pytest

from replay.cli import main
from tracking.config import AssociationConfig, TrackerConfig, preset
from tracking.errors import ConfigError
from tracking.fieldmap import FieldConfig
from tracking.image_motion import ImageMotionConfig
from tracking.motion import CameraMount
from tracking.overlay import check_choices, override
from tracking.segment.onnx_yolo import OnnxConfig


class Colour(enum.Enum):
    RED = "red"
    GREEN = "green"


@dataclass(frozen=True)
class Inner:
    size: tuple[int, int] = (2, 3)
    names: tuple[str, ...] = ()
    limit: float | None = None

    def __post_init__(self) -> None:
        if min(self.size) < 1:
            raise ValueError(f"size must be >= 1 each, got {self.size}")


@dataclass(frozen=True)
class Outer:
    mode: Literal["a", "b"] = "a"
    colour: Colour = Colour.RED
    count: int = 1
    rate: float = 0.5
    flag: bool = False
    inner: Inner = field(default_factory=Inner)

    def __post_init__(self) -> None:
        check_choices(self)
        if self.count < 0:
            raise ValueError(f"count must be >= 0, got {self.count}")


def test_override_converts_what_fits():
    cfg = override(
        Outer(),
        {"mode": "b", "colour": "green", "count": 3, "rate": 2, "inner": {"size": [4, 5], "names": ["x"], "limit": 1}},
    )
    assert cfg == Outer("b", Colour.GREEN, 3, 2.0, False, Inner((4, 5), ("x",), 1.0))
    assert isinstance(cfg.rate, float) and isinstance(cfg.inner.limit, float)
    assert override(Outer(), {"colour": "GREEN"}).colour is Colour.GREEN  # by name too


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"mode": "c"}, "src: mode: got 'c', expected one of 'a', 'b'"),
        ({"colour": "blue"}, "src: colour: got 'blue', expected one of 'red', 'green'"),
        ({"count": 1.5}, "src: count: got 1.5, expected an integer"),
        ({"count": True}, "src: count: got True, expected an integer"),
        ({"rate": "fast"}, "src: rate: got 'fast', expected a number"),
        ({"flag": 1}, "src: flag: got 1, expected true or false"),
        ({"inner": {"size": [1]}}, "src: inner.size: got [1], expected a list of 2 (each an integer)"),
        ({"inner": {"size": [1, "x"]}}, "src: inner.size: got [1, 'x'], expected a list of 2 (each an integer)"),
        ({"inner": {"names": "x"}}, "src: inner.names: got 'x', expected a list (each a string)"),
        ({"inner": {"limit": "x"}}, "src: inner.limit: got 'x', expected a number or none"),
        ({"inner": 3}, "src: inner: got 3, expected a table"),
        ({"inner": {"size": [0, 1]}}, "src: inner.size: must be >= 1 each, got (0, 1)"),
        ({"count": -1, "rate": 1.0}, "src: count: must be >= 0, got -1"),
        ({"inner": {"sise": [1, 1]}}, "src: inner.sise: unknown key 'sise' (known: limit, names, size)"),
    ],
)
def test_override_rejects_in_one_line(values, message):
    with pytest.raises(ConfigError) as e:
        override(Outer(), values, "src")
    assert str(e.value) == message


def test_choices_checked_when_built_directly():
    with pytest.raises(ValueError, match="mode: got 'c'"):
        Outer(mode="c")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="matching: got 'best', expected one of 'most', 'gain'"):
        AssociationConfig(matching="best")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="name: got 'sort'"):
        TrackerConfig(name="sort")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: FieldConfig(cell_m=0), "cell_m must be > 0"),
        (lambda: FieldConfig(birth_max_overlap=1.5), "birth_max_overlap must be in"),
        (lambda: FieldConfig(position_only_t_p=-1.0), "position_only_t_p must be > -1"),
        (lambda: ImageMotionConfig(keyframe_shift_frac=1.0), "keyframe_shift_frac must be in"),
        (lambda: ImageMotionConfig(yaw_sign=0.5), "yaw_sign must be -1 or 1"),
        (lambda: CameraMount(max_gap_s=0), "max_gap_s must be > 0"),
        (lambda: OnnxConfig(max_det=0), "max_det must be >= 1"),
        (lambda: AssociationConfig(alpha_active=-0.1), "alphas must be >= 0"),
    ],
)
def test_range_checks(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_default_tracker_config_is_the_default_preset():
    assert TrackerConfig() == preset("field")
    assert preset("paper").name == "paper" and preset("paper").association == AssociationConfig()


# -- through the CLI: a bad value in TOML or --set is one line on stderr and exit 2 -------------------------


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A two-image drive: commands get past opening it, so only the config can stop them."""
    root = tmp_path_factory.mktemp("frames")
    img = np.full((64, 48, 3), 90, np.uint8)
    cv2.circle(img, (24, 32), 10, (40, 170, 60), -1)
    for k in range(2):
        cv2.imwrite(str(root / f"{k:06d}.png"), img)
    return root


BAD = [
    # (TOML text, --set, what stderr must name)
    ('[tracker.association]\nmatching = "best"\n', "tracker.association.matching='best'", "tracker.association.matching: got 'best', expected one of 'most', 'gain'"),  # noqa: E501
    ("[tracker.features]\nn_fd = 0\n", "tracker.features.n_fd=0", "tracker.features.n_fd: must be >= 1, got 0"),
    ("[tracker.features]\nnfd = 3\n", "tracker.features.nfd=3", "tracker.features.nfd: unknown key 'nfd'"),
    ("[tracker.features]\nn_fd = 2.5\n", "tracker.features.n_fd=2.5", "tracker.features.n_fd: got 2.5, expected an integer"),  # noqa: E501
    ('[tracker]\nname = "sort"\n', "tracker.name='sort'", "tracker.name: got 'sort', expected one of 'paper', 'field'"),
    ("[tracker.fieldmap]\ncell_m = -1\n", "tracker.fieldmap.cell_m=-1", "tracker.fieldmap.cell_m: must be > 0, got -1"),
]


def _one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert needle in err, err


@pytest.mark.parametrize("command", ["replay", "track"])
@pytest.mark.parametrize(("toml", "item", "needle"), BAD, ids=[b[1] for b in BAD])
def test_bad_config_toml_and_set(tmp_path, capsys, folder, command, toml, item, needle):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    out = str(tmp_path / "out")
    _one_line_exit_2(capsys, [command, str(folder), "--out", out, "--config", str(cfg)], f"{cfg}: {needle}")
    _one_line_exit_2(capsys, [command, str(folder), "--out", out, "--set", item], needle)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["replay", "track"])
def test_malformed_set_and_toml(tmp_path, capsys, folder, command):
    out = str(tmp_path / "out")
    _one_line_exit_2(capsys, [command, str(folder), "--out", out, "--set", "tracker.features.n_fd"], "KEY=VALUE")
    bad = tmp_path / "broken.toml"
    bad.write_text("[tracker\n")
    _one_line_exit_2(capsys, [command, str(folder), "--out", out, "--config", str(bad)], "invalid TOML")
