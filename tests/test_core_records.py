import numpy as np
import pytest

from replay.mots import MotsWriter, read_mots
from replay.records import Frame, Selection
from tracking.errors import ConfigError
from tracking.instances import Instances
from tracking.overlay import override


def _labels() -> np.ndarray:
    lab = np.zeros((20, 30), np.int32)
    lab[2:6, 3:9] = 1
    lab[10:18, 20:25] = 2
    lab[11, 21] = 0
    return lab


def test_instances_from_label_image_crops_tightly():
    inst = Instances.from_label_image(_labels())
    assert len(inst) == 2
    np.testing.assert_array_equal(inst.boxes, [[3, 2, 9, 6], [20, 10, 25, 18]])
    np.testing.assert_array_equal(inst.origins, [[3, 2], [20, 10]])
    assert inst.areas.tolist() == [24, 39]
    np.testing.assert_array_equal(inst.label_image(), _labels())


def test_instances_rejects_mask_outside_image():
    with pytest.raises(ValueError, match="leaves image"):
        Instances.from_crops([np.ones((5, 5), bool)], [(28, 0)], (20, 30))


def test_instances_select_and_empty():
    inst = Instances.from_label_image(_labels())
    one = inst.select([1])
    assert len(one) == 1 and one.areas[0] == 39
    assert len(Instances.empty((4, 4))) == 0


def test_mots_roundtrip(tmp_path):
    inst = Instances.from_label_image(_labels())
    path = tmp_path / "gt.txt"
    with MotsWriter(path) as w:
        w.write(0, np.array([1001, 1002]), inst)
        w.write(3, np.array([1002]), inst.select([1]))
    frames = read_mots(path)
    assert sorted(frames) == [0, 3]
    assert frames[0].ids.tolist() == [1001, 1002]
    np.testing.assert_array_equal(frames[0].instances.label_image(), _labels())
    assert frames[3].instances.areas.tolist() == [39]


def test_mots_writer_leaves_nothing_on_error(tmp_path):
    path = tmp_path / "t.txt"
    with pytest.raises(RuntimeError), MotsWriter(path):
        raise RuntimeError("boom")
    assert not path.exists() and not list(tmp_path.iterdir())


def test_frame_validates_image():
    with pytest.raises(ValueError, match="HxWx3"):
        Frame(0, 0, np.zeros((4, 4), np.uint8), "/cam", "x.mcap")


def test_selection_validates():
    with pytest.raises(ValueError):
        Selection(every=0)
    with pytest.raises(ValueError):
        Selection(start_s=2, end_s=1)


def test_override_nested_and_unknown():
    from dataclasses import dataclass, field

    @dataclass(frozen=True)
    class Inner:
        a: float = 1.0

    @dataclass(frozen=True)
    class Outer:
        inner: Inner = field(default_factory=Inner)
        name: str = "x"

    cfg = override(Outer(), {"inner": {"a": 2}, "name": "y"})
    assert cfg.inner.a == 2.0 and cfg.name == "y"
    with pytest.raises(ConfigError, match="unknown key 'b'"):
        override(Outer(), {"inner": {"b": 1}})
    with pytest.raises(ConfigError, match=r"name: got 3, expected a string"):
        override(Outer(), {"name": 3})
