"""Simulated drives in every format, split ROS 1 bags, pose streams, and flat memory while streaming."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from readers_helpers import IMAGE_TOPIC, frame_image, jpeg, write_ros2_mcap
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.typesys import Stores, get_typestore

from replay.drive import open_drive
from replay.records import Selection
from tracking.errors import Warnings

FORMATS = ("mcap", "ros2bag", "ros1bag", "folder")


def quiet() -> Warnings:
    return Warnings(echo=False)


@pytest.mark.slow  # ~20 s on a loaded 2-core box; frames per format stay covered by test_sim_drive
def test_simulated_drives_read_back_identically_in_every_format(sim_drive):
    read = {}
    for fmt in FORMATS:
        out = sim_drive(frames=12, fmt=fmt, seed=4)
        d = open_drive(out, quiet())
        assert d.format == fmt and d.ground_truth() == out / "gt.txt"
        scene = d.scene()
        frames = list(d.frames())
        assert [f.t_ns for f in frames] == [int(row[0]) for row in scene["trajectory"]]
        assert frames[0].shape == (scene["image_height"], scene["image_width"])
        picked = [f.index for f in d.frames(selection=Selection(start_s=0.3, end_s=0.7, every=2))]
        read[fmt] = (frames, list(d.odometry()), list(d.sprays()), picked)
    ref_frames, ref_odom, ref_sprays, ref_picked = read["mcap"]
    assert ref_picked == [5, 7, 9]  # 15 fps: [0.3 s, 0.7 s) holds frames 5..10
    assert ref_odom and [f.index for f in ref_frames] == list(range(len(ref_frames)))
    for fmt in FORMATS[1:]:
        frames, odom, sprays, picked = read[fmt]
        assert picked == ref_picked
        assert [(f.index, f.t_ns, f.data) for f in frames] == [(f.index, f.t_ns, f.data) for f in ref_frames]
        assert all(np.array_equal(a.image, b.image) for a, b in zip(frames, ref_frames, strict=True))
        if fmt != "folder":  # a folder holds images only
            assert [(o.t_ns, o.x, o.y, o.yaw) for o in odom] == [(o.t_ns, o.x, o.y, o.yaw) for o in ref_odom]
            assert [(s.t_ns, s.nozzle, s.dose_ml) for s in sprays] == [
                (s.t_ns, s.nozzle, s.dose_ml) for s in ref_sprays
            ]


def _ros1_bag(path, ks, extra_pose=False):
    store = get_typestore(Stores.ROS1_NOETIC)
    img_t = store.types["sensor_msgs/msg/CompressedImage"]
    hdr_t, time_t = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    with Bag1Writer(path) as bag:
        conn = bag.add_connection(IMAGE_TOPIC, "sensor_msgs/msg/CompressedImage", typestore=store)
        if extra_pose:
            pconn = bag.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
            tconn = bag.add_connection("/tf_base", "geometry_msgs/msg/TransformStamped", typestore=store)
        for k in ks:
            t = 1_000_000_000 + k * 100_000_000
            hdr = hdr_t(seq=k, stamp=time_t(sec=t // 10**9, nanosec=t % 10**9), frame_id="cam")
            msg = img_t(header=hdr, format="jpeg", data=np.frombuffer(jpeg(frame_image(k)), np.uint8))
            bag.write(conn, t, store.serialize_ros1(msg, "sensor_msgs/msg/CompressedImage"))
            if extra_pose:
                g = store.types
                q = g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(k / 20), w=math.cos(k / 20))
                p = g["geometry_msgs/msg/Point"](x=float(k), y=2.0, z=0.0)
                pose = g["geometry_msgs/msg/PoseStamped"](
                    header=hdr, pose=g["geometry_msgs/msg/Pose"](position=p, orientation=q)
                )
                bag.write(pconn, t, store.serialize_ros1(pose, "geometry_msgs/msg/PoseStamped"))
                v = g["geometry_msgs/msg/Vector3"](x=float(-k), y=1.0, z=0.0)
                tf = g["geometry_msgs/msg/TransformStamped"](
                    header=hdr,
                    child_frame_id="base",
                    transform=g["geometry_msgs/msg/Transform"](translation=v, rotation=q),
                )
                bag.write(tconn, t, store.serialize_ros1(tf, "geometry_msgs/msg/TransformStamped"))


def test_split_ros1_bags_are_one_drive_and_pose_types_read(tmp_path):
    folder = tmp_path / "split"
    folder.mkdir()
    _ros1_bag(folder / "drive_1.bag", range(5, 10))
    _ros1_bag(folder / "drive_0.bag", range(0, 5), extra_pose=True)
    d = open_drive(folder, quiet())
    assert d.format == "ros1bag"
    frames = list(d.frames())
    assert [f.index for f in frames] == list(range(10))
    assert [f.t_ns for f in frames] == [1_000_000_000 + k * 100_000_000 for k in range(10)]
    assert all(f.data == jpeg(frame_image(f.index)) for f in frames)
    pose = list(d.odometry("/pose"))
    assert [(p.x, p.y) for p in pose] == [(float(k), 2.0) for k in range(5)]
    assert pose[3].yaw == pytest.approx(2 * 3 / 20)
    tf = list(d.odometry("/tf_base"))
    assert [p.x for p in tf] == [float(-k) for k in range(5)]


def _peak_bytes(path, end_s):
    d = open_drive(path, quiet())
    tracemalloc.start()
    n = sum(1 for _ in d.frames(selection=Selection(end_s=end_s)))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return n, peak


def test_memory_does_not_grow_with_drive_length(tmp_path):
    path = tmp_path / "long.mcap"
    write_ros2_mcap(path, frames=600, chunk_size=32_000, odom=True, sprays=False)
    n_short, short = _peak_bytes(path, 4.0)
    n_long, long = _peak_bytes(path, None)
    assert (n_short, n_long) == (60, 600)
    assert long < short * 1.5 + 256_000, (short, long)


def test_bag_folder_counts_are_checked_against_metadata(sim_drive, tmp_path):
    import shutil

    folder = tmp_path / "drive"
    shutil.copytree(sim_drive(frames=12, fmt="ros2bag", seed=4) / "drive", folder)
    meta = folder / "metadata.yaml"
    text = meta.read_text()
    marker = "  - message_count: 12\n    topic_metadata:\n      name: /camera/down/image_raw/compressed"
    assert marker in text
    meta.write_text(text.replace(marker, marker.replace("count: 12", "count: 15")))
    w = quiet()
    d = open_drive(folder, w)
    assert len(list(d.frames())) == 12
    assert w.counts.get("count_mismatch") == 1 and "metadata says 15 messages, the storage holds 12" in w.messages[0]
