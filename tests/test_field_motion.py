"""Ego-motion from images and odometry, and the field geometry it feeds (synthetic ground, no drive)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from replay.records import OdomSample
from tracking.fieldmap import advance_pose, field_to_image, image_to_field
from tracking.image_motion import ImageMotionConfig, ImageMotionEstimator
from tracking.motion import (
    CameraMount,
    Motion,
    OdometryMotion,
    motions_from_poses,
    odometry_motion,
    odometry_poses,
)

G = 0.0014 * 2  # ground sampling of the half-size synthetic images (m/px)
SHAPE = (540, 405)


def texture(seed: int = 0, size: tuple[int, int] = (2400, 1200)) -> np.ndarray:
    """Soil-like grey texture (uint8), one texel per image pixel of ground, origin at its centre."""
    rng = np.random.default_rng(seed)
    t = np.zeros(size, np.float32)
    for sigma, amp in ((1.0, 0.5), (3.0, 1.0), (9.0, 1.0)):
        t += amp * cv2.GaussianBlur(rng.standard_normal(size).astype(np.float32), (0, 0), sigma)
    t = (t - t.min()) / (t.max() - t.min())
    return (40 + 180 * t).astype(np.uint8)


def view(tex: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """The BGR image of ``tex`` seen from camera ``pose`` (along, across, yaw), field convention."""
    h, w = SHAPE
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    f = image_to_field(np.stack([xs.ravel(), ys.ravel()], 1), np.asarray(pose, float), G, (w / 2, h / 2))
    th, tw = tex.shape
    col = (f[:, 1] / G + tw / 2).reshape(h, w).astype(np.float32)
    row = (-f[:, 0] / G + th / 2).reshape(h, w).astype(np.float32)
    g = cv2.remap(tex, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)


@pytest.fixture(scope="module")
def tex() -> np.ndarray:
    return texture()


def test_motion_record_validates() -> None:
    with pytest.raises(ValueError):
        Motion(0, 0, 0, 0.5, "gps")
    with pytest.raises(ValueError):
        Motion(0, 0, 0, 1.5, "image")
    assert not Motion.none().known and Motion(1, 2, 0, 1, "image").known


def test_projection_roundtrip_and_forward_moves_plants_down() -> None:
    pts = np.array([[0.3, -0.1], [-0.2, 0.25]])
    for pose in (np.array([0.1, 0.02, 0.0]), np.array([1.0, -0.3, 0.05])):
        px = field_to_image(pts, pose, G, (200.0, 270.0))
        assert np.allclose(image_to_field(px, pose, G, (200.0, 270.0)), pts)
    a = field_to_image(pts, np.array([0.0, 0.0, 0.0]), G, (200.0, 270.0))
    b = field_to_image(pts, np.array([0.01, 0.0, 0.0]), G, (200.0, 270.0))
    assert np.allclose(b - a, [[0.0, 0.01 / G]] * 2)  # forward: +dy
    c = field_to_image(pts, np.array([0.0, 0.01, 0.0]), G, (200.0, 270.0))
    assert np.allclose(c - a, [[-0.01 / G, 0.0]] * 2)  # camera to the right: plants move left


def test_poses_to_motions_and_back() -> None:
    rng = np.random.default_rng(3)
    poses = np.cumsum(np.c_[rng.normal(0.02, 0.01, 30), rng.normal(0, 0.003, 30), rng.normal(0, 0.004, 30)], 0)
    pose = poses[0]
    for m in motions_from_poses(poses, G * 1000)[1:]:
        pose = advance_pose(pose, m, G)
    assert np.allclose(pose, poses[-1], atol=1e-9)


def _drive(tex: np.ndarray, steps: list[tuple[float, float, float]], est: ImageMotionEstimator, drop: int = -1):
    """Shifts (true, measured) along a drive of per-frame (d_along_px, d_across_px, dyaw) steps."""
    pose = np.array([-0.8, 0.0, 0.0])
    out = []
    t = 0
    est.update(view(tex, pose), t)
    for k, (ua, uc, dyaw) in enumerate(steps):
        n = 2 if k == drop else 1  # a dropped frame: the camera moved twice as far in twice the time
        m_true = Motion(-uc * n, ua * n, dyaw * n, 1.0, "image")
        pose = advance_pose(pose, m_true, G)
        t += n * 66_666_667
        out.append((m_true, est.update(view(tex, pose), t)))
    return out


@pytest.mark.parametrize("keyframe", [0.12, 0.0])
def test_image_motion_forward_stop_reverse_and_drop(tex: np.ndarray, keyframe: float) -> None:
    steps = [(9.0, 0.3, 0.0)] * 8 + [(0.0, 0.0, 0.0)] * 4 + [(-9.0, -0.2, 0.0)] * 8
    est = ImageMotionEstimator(ImageMotionConfig(scale=0.5, keyframe_shift_frac=keyframe))
    res = _drive(tex, steps, est, drop=5)
    err = np.array([(m.dx_px - t.dx_px, m.dy_px - t.dy_px) for t, m in res])
    assert np.abs(err).max() < 0.3, err
    assert abs(err[:, 1].sum()) < 1.0  # integrated along the drive
    assert all(m.confidence > 0.5 and m.source == "image" for _, m in res)
    assert res[5][1].dy_px == pytest.approx(18.0, abs=0.3)  # the double shift over the dropped frame


@pytest.mark.parametrize("scale", [0.25, 0.3])
def test_image_motion_patch_is_the_grey_frame_downscaled(tex: np.ndarray, scale: float) -> None:
    """Power-of-two scales halve the colour ROI and convert it to grey; other scales resize the grey frame.
    Both give the same patch as cutting the ROI from the downscaled grey frame, up to rounding."""
    img = view(tex, np.array([0.0, 0.0, 0.0]))
    img[..., 0] //= 2  # not grey: the conversion's weights matter
    est = ImageMotionEstimator(ImageMotionConfig(scale=scale))
    patch = est._patch(img)
    y0, x0, ph, pw = est._roi
    small = cv2.resize(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    want = small[y0 : y0 + ph, x0 : x0 + pw].astype(np.float32)
    assert patch.shape == want.shape and patch.shape[0] % 2 == 0
    assert np.abs(patch - want).max() <= 1.0


@pytest.mark.parametrize(("scale", "yaw"), [(0.25, True), (0.3, True), (0.5, False)])
def test_image_motion_other_scales_measure_the_shift(tex: np.ndarray, scale: float, yaw: bool) -> None:
    est = ImageMotionEstimator(ImageMotionConfig(scale=scale, estimate_yaw=yaw))
    res = _drive(tex, [(9.0, 0.3, 0.0)] * 6, est)
    err = np.array([(m.dx_px - t.dx_px, m.dy_px - t.dy_px) for t, m in res])
    assert np.abs(err).max() < 1.0, err


def test_image_motion_small_yaw(tex: np.ndarray) -> None:
    steps = [(9.0, 0.0, 0.004)] * 10
    res = _drive(tex, steps, ImageMotionEstimator(ImageMotionConfig(scale=0.5)))
    yaw = np.array([m.dyaw_rad for _, m in res])
    assert np.all(yaw > 0)
    assert yaw.sum() == pytest.approx(0.04, rel=0.25)


def test_low_texture_falls_back_to_last_velocity(tex: np.ndarray) -> None:
    est = ImageMotionEstimator(ImageMotionConfig(scale=0.5))
    pose = np.array([0.0, 0.0, 0.0])
    assert not est.update(view(tex, pose), 0).known
    for k in range(1, 4):
        pose = pose + np.array([9.0 * G, 0.0, 0.0])
        est.update(view(tex, pose), k * 66_666_667)
    flat = np.full((*SHAPE, 3), 128, np.uint8)
    m = est.update(flat, 5 * 66_666_667)  # two frame times later
    assert m.confidence < est.config.min_confidence
    assert m.dy_px == pytest.approx(18.0, abs=0.5)


def _samples(n: int = 40, v: float = 0.375, lateral: float = 0.0) -> list[OdomSample]:
    t = np.arange(n) * 33_333_333
    return [OdomSample(int(ti), v * ti / 1e9, lateral * ti / 1e9, 0.0, "/odom") for ti in t]


def test_odometry_motion_in_pixels_with_ros_lateral() -> None:
    samples = _samples(lateral=0.1)  # base drifts to its left (ROS +y) at 0.1 m/s
    frames = [int(k * 66_666_667) for k in range(15)]
    ms = odometry_motion(samples, frames, 1.4)
    assert not ms[0].known
    dy = np.array([m.dy_px for m in ms[1:]])
    dx = np.array([m.dx_px for m in ms[1:]])
    assert np.allclose(dy, 0.375 / 15 / 0.0014, rtol=1e-3)  # 17.9 px/frame, plants move down
    assert np.allclose(dx, 0.1 / 15 / 0.0014, rtol=1e-3)  # camera to the left: the ground moves right
    assert all(m.confidence == 1.0 and m.source == "odometry" for m in ms[1:])
    late = odometry_motion(samples, [frames[-1], int(5e9)], 1.4)
    assert late[1].confidence == 0.0


def test_odometry_lever_arm_and_streaming() -> None:
    mount = CameraMount(gsd_mm=1.4, offset_along_m=0.3)
    turn = [OdomSample(int(k * 33_333_333), 0.0, 0.0, 0.01 * k) for k in range(20)]
    poses = odometry_poses(turn, [0, 19 * 33_333_333], mount)
    yaw = 0.19
    assert np.allclose(poses[1], [0.3 * math.cos(yaw), -0.3 * math.sin(yaw), yaw])  # turning left
    stream = OdometryMotion(turn, mount)
    frames = [k * 66_666_667 for k in range(9)]
    batch = odometry_motion(turn, frames, 1.4, mount)
    for t, m in zip(frames, batch, strict=True):
        s = stream.at(t)
        assert (s.dx_px, s.dy_px, s.dyaw_rad) == pytest.approx((m.dx_px, m.dy_px, m.dyaw_rad))


def test_odometry_in_any_order_and_across_the_yaw_wrap() -> None:
    mount = CameraMount(gsd_mm=1.4)
    # turning left through +pi: the raw yaw wraps to -pi, the motion must not jump by 2 pi
    turn = [OdomSample(int(k * 33_333_333), 0.01 * k, 0.0, math.remainder(3.1 + 0.01 * k, math.tau)) for k in range(20)]
    shuffled = [turn[k] for k in np.random.default_rng(0).permutation(len(turn))]
    frames = [k * 66_666_667 for k in range(9)]
    stream = OdometryMotion(shuffled, mount)
    got = [stream.at(t) for t in frames]
    want = odometry_motion(turn, frames, 1.4, mount)
    for s, m in zip(got[1:], want[1:], strict=True):
        assert (s.dx_px, s.dy_px, s.dyaw_rad, s.confidence) == pytest.approx((m.dx_px, m.dy_px, m.dyaw_rad, 1.0))
        assert s.dyaw_rad == pytest.approx(0.02)


def test_frames_too_small_for_image_motion_are_one_line_exit_2(tmp_path, capsys):
    from replay.cli import main

    folder = tmp_path / "tiny"
    folder.mkdir()
    for i in range(3):
        img = np.full((60, 80, 3), 60, np.uint8)
        img[20:40, 30 + i : 50 + i] = (40, 160, 60)
        cv2.imwrite(str(folder / f"{i:04d}.png"), img)
    assert main(["track", str(folder), "--out", str(tmp_path / "t"), "--motion", "image", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "--motion none" in err, err
