"""Real files written by other tools (../shared/data/fixtures): list their topics or fail cleanly."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from replay.cli import main
from replay.drive import open_drive
from tracking.errors import DecodeError, DriveError, TopicError, Warnings

FIXTURES = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "fixtures"
pytestmark = pytest.mark.skipif(not FIXTURES.is_dir(), reason="../shared/data/fixtures is absent")

# path -> (format, messages, {topic: count}) of the fixtures that hold messages
READABLE = {
    "ros2/talker": ("ros2bag", 20, {"/topic": 10, "/rosout": 10, "/parameter_events": 0}),
    "ros2/talker_sqlite3": ("ros2bag", 20, {"/topic": 10, "/rosout": 10, "/parameter_events": 0}),
    "ros2/convert_b": ("ros2bag", 75, {"a_empty": 25, "c_strings": 50}),
    "ros2/cdr_test": ("ros2bag", 7, {"/array_topic": 4, "/test_topic": 3}),
    "ros2/wrong_rmw_test": ("ros2bag", 7, {"/array_topic": 4, "/test_topic": 3}),
    "ros2/only_services.mcap": ("mcap", 12, {"/add_two_ints/_service_event": 12}),
    "ros1/example.bag": ("ros1bag", 8647, {"/tf": 2688, "/turtle1/pose": 1344, "/rosout": 10}),
    "ros1/example-lz4.bag": ("ros1bag", 8647, {"/tf": 2688, "/turtle1/pose": 1344, "/rosout": 10}),
    "ros1/example-bz2.bag": ("ros1bag", 8647, {"/tf": 2688, "/turtle1/pose": 1344, "/rosout": 10}),
}
FAILING = {"ros1/no-messages.bag": "no topics and no messages", "ros1/empty-file.bag": "empty file"}


@pytest.mark.parametrize("name", sorted(READABLE))
def test_info_lists_topics(name, capsys):
    fmt, messages, counts = READABLE[name]
    assert main(["info", str(FIXTURES / name), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["format"] == fmt and info["messages"] == messages
    got = {t["name"]: t["count"] for t in info["topics"]}
    assert {k: got.get(k) for k in counts} == counts
    assert all(t["kind"] == "other" for t in info["topics"])  # none of them holds images
    assert main(["info", str(FIXTURES / name)]) == 0
    assert "topics:" in capsys.readouterr().out


@pytest.mark.parametrize("name", sorted(READABLE))
def test_no_image_topic_is_one_clear_error(name):
    d = open_drive(FIXTURES / name, Warnings(echo=False))
    with pytest.raises(TopicError, match="no image topic"):
        next(d.frames())


@pytest.mark.parametrize("name", sorted(FAILING))
def test_empty_bags_fail_with_one_line(name, capsys):
    with pytest.raises(DriveError, match=FAILING[name]):
        open_drive(FIXTURES / name, Warnings(echo=False))
    assert main(["info", str(FIXTURES / name)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and FAILING[name] in err and "Traceback" not in err


def test_talker_folder_reads_all_messages_despite_qos_mismatch():
    w = Warnings(echo=False)
    d = open_drive(FIXTURES / "ros2/talker", w)
    assert {t.name: t.count for t in d.topics()}["/topic"] == 10 and "count_mismatch" not in w.counts


def test_schemas_that_cannot_be_decoded_say_so():
    d = open_drive(FIXTURES / "ros2/wrong_rmw_test", Warnings(echo=False))
    with pytest.raises(DecodeError, match="wrong_format"):
        d._reader.deserializer("/test_topic")
    services = open_drive(FIXTURES / "ros2/only_services.mcap", Warnings(echo=False))
    assert services.topics()[0].msgtype == "example_interfaces/srv/AddTwoInts_Event"


def test_ros1_and_ros2_messages_deserialize():
    d = open_drive(FIXTURES / "ros1/example-lz4.bag", Warnings(echo=False))
    deser = d._reader.deserializer("/turtle1/pose")
    msg = deser(next(d._reader.messages(("/turtle1/pose",))).data)
    assert hasattr(msg, "x") and hasattr(msg, "theta")
    d = open_drive(FIXTURES / "ros2/talker_sqlite3", Warnings(echo=False))
    m = next(d._reader.messages(("/topic",)))
    assert "Hello" in d._reader.deserializer("/topic")(m.data).data
    d = open_drive(FIXTURES / "ros2/talker", Warnings(echo=False))
    m = next(d._reader.messages(("/topic",)))
    assert "Hello" in d._reader.deserializer("/topic")(m.data).data


REAL = FIXTURES.parent / "real" / "lettucemots_0003_000000.jpg"


@pytest.mark.skipif(not REAL.is_file(), reason="../shared/data/real is absent")
def test_real_lettucemots_frame_in_a_kitti_layout(tmp_path):
    seq = tmp_path / "LettuceMOTS" / "images" / "0003"
    seq.mkdir(parents=True)
    (seq / "000000.jpg").write_bytes(REAL.read_bytes())
    (tmp_path / "LettuceMOTS" / "instances_txt").mkdir()
    (tmp_path / "LettuceMOTS" / "instances_txt" / "0003.txt").write_text("")
    d = open_drive(tmp_path / "LettuceMOTS", Warnings(echo=False))  # the root with one sequence
    assert d.format == "kitti" and d.ground_truth().name == "0003.txt"
    (frame,) = d.frames()
    assert frame.shape == (1080, 810) and frame.index == 0 and frame.data == REAL.read_bytes()
