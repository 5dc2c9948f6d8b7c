"""The batched shape kernels against their per-plant references."""

import cv2
import numpy as np
import pytest

from tracking.instances import Instances
from tracking.shape import (
    ANGLE_DIVISOR_DEG,
    collinear,
    ellipse_features,
    fourier_descriptors,
    outer_contour,
    pixel_moments,
    shape_features,
)
from tracking.shape_batch import Packed, ellipse_fit_packed, fourier_descriptors_packed, perimeter_packed


def _blobs(seed: int = 0, n: int = 12) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        h, w = rng.integers(20, 120, 2)
        m = np.zeros((h, w), np.uint8)
        axes = (int(w // 3), int(h // 3))
        cv2.ellipse(m, (int(w // 2), int(h // 2)), axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        m[rng.random((h, w)) < 0.05] = 1  # specks: several pieces, odd contours
        out.append(m.astype(bool))
    # tiny and degenerate ones: a point, a line, a 2x2 square
    out += [np.ones((1, 1), bool), np.ones((1, 7), bool), np.ones((2, 2), bool), np.ones((3, 3), bool)]
    return out


@pytest.mark.parametrize("n_fd,floor", [(5, 1e-3), (1, 0.0), (9, 1.0)])
def test_packed_fd_equals_the_per_contour_reference(n_fd, floor):
    masks = _blobs()
    contours = [outer_contour(m) for m in masks]
    got = fourier_descriptors_packed(Packed.of(contours), n_fd, floor)
    ref = np.array([fourier_descriptors(c, n_fd, floor) for c in contours])
    assert got.shape == ref.shape
    assert np.array_equal(got, ref)  # bit for bit
    assert np.any(ref != 0)


def test_fd_is_the_fft_of_the_centroid_distances():
    # the direct DFT of the needed harmonics against numpy's FFT (the formula before), long contours included
    masks = _blobs(2) + [np.pad(np.ones((400, 300), bool), 1)]
    for c in (outer_contour(m) for m in masks):
        if len(c) < 14:
            continue
        pts = c.astype(np.float64)
        spec = np.abs(np.fft.rfft(np.hypot(*(pts - pts.mean(axis=0)).T))) / len(c)
        want = spec[2:8] / max(spec[1], 1e-3 * spec[0])
        np.testing.assert_allclose(fourier_descriptors(c, 6), want, rtol=1e-9, atol=1e-12)


def test_fd_of_a_float_contour_keeps_its_fractions():
    t = np.linspace(0.0, 2 * np.pi, 50, endpoint=False)
    c = np.stack([20.3 + 5.4 * np.cos(t) + 0.7 * np.cos(3 * t), 11.6 + 4.1 * np.sin(t)], axis=1)  # sub-pixel
    spec = np.abs(np.fft.rfft(np.hypot(*(c - c.mean(axis=0)).T))) / len(c)
    want = spec[2:7] / max(spec[1], 1e-3 * spec[0])
    np.testing.assert_allclose(fourier_descriptors(c, 5), want, rtol=1e-9, atol=1e-12)


def test_packed_fd_of_no_contours():
    assert fourier_descriptors_packed(Packed.of([]), 5, 1e-3).shape == (0, 5)


def test_pixel_moments_equal_cv2_moments():
    masks = _blobs(3)
    area, centroid = pixel_moments(masks)
    for i, m in enumerate(masks):
        mo = cv2.moments(m.view(np.uint8), binaryImage=True)
        assert area[i] == mo["m00"]
        assert centroid[i, 0] == mo["m10"] / mo["m00"] and centroid[i, 1] == mo["m01"] / mo["m00"]


def test_shape_features_equal_the_per_plant_reference():
    masks = _blobs(5)
    origins = np.array([(10 * i, 5 * i) for i in range(len(masks))])
    inst = Instances.from_crops(masks, origins, (700, 900))
    s = shape_features(inst)
    for i, m in enumerate(inst.masks):
        c = outer_contour(m)
        assert np.array_equal(s.fd[i], fourier_descriptors(c))
        mo = cv2.moments(m.view(np.uint8), binaryImage=True)
        assert s.area[i] == mo["m00"]
        assert s.centroid[i, 0] == mo["m10"] / mo["m00"] + inst.origins[i, 0]


def _contours(seed: int, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for m in _blobs(seed, n):
        c = outer_contour(m)
        out.append(c + rng.integers(-3000, 3000, 2).astype(np.int32) if rng.random() < 0.5 else c)  # any position
    return out


def test_packed_ellipse_fit_is_cv2_fit_ellipse_where_ok():
    contours = _contours(7, 300)
    w, h, ang, ok = ellipse_fit_packed(Packed.of(contours))
    assert ok.mean() > 0.9  # most contours are fitted in the batch; the rest fall back to cv2
    for i in np.flatnonzero(ok):
        (_, _), (rw, rh), ra = cv2.fitEllipse(contours[i].reshape(-1, 1, 2))
        assert (w[i], h[i], ang[i]) == (np.float32(rw), np.float32(rh), np.float32(ra)), i
    assert not ok[[len(c) < 6 for c in contours]].any()


def test_shape_features_ellipse_and_perimeter_equal_cv2():
    masks = _blobs(11, 60)
    inst = Instances.from_crops(masks, np.zeros((len(masks), 2), np.int32), (700, 900))
    s = shape_features(inst)
    for i, m in enumerate(inst.masks):
        c = outer_contour(m)
        major, minor, theta = ellipse_features(c)
        assert (s.major[i], s.minor[i], s.angle[i]) == (major, minor, theta / ANGLE_DIVISOR_DEG)
        assert s.perimeter[i] == (cv2.arcLength(c.reshape(-1, 1, 2), True) if len(c) > 1 else 0.0)


def test_packed_perimeter_of_odd_contours():
    contours = [np.zeros((0, 2), np.int32), np.array([[3, 4]], np.int32), np.array([[0, 0], [5, 5], [9, 0]], np.int32)]
    got = perimeter_packed(Packed.of(contours))
    assert got[0] == 0.0 and got[1] == 0.0
    assert got[2] == cv2.arcLength(contours[2].reshape(-1, 1, 2), True)


def _lines() -> list[np.ndarray]:
    out = []
    for p0, p1 in [((3, 5), (29, 5)), ((4, 2), (4, 30)), ((2, 2), (30, 30)), ((30, 3), (6, 27)), ((1, 1), (25, 13))]:
        m = np.zeros((40, 40), np.uint8)
        cv2.line(m, p0, p1, 1, 1)
        out.append(m.astype(bool))
    return out


def test_collinear_points():
    assert collinear(np.array([[0, 0], [2, 4], [5, 10], [-1, -2]]))
    assert collinear(np.zeros((4, 2), np.int32))
    assert not collinear(np.array([[0, 0], [2, 4], [5, 11]]))
    assert not collinear(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))


def test_straight_line_shapes_do_not_depend_on_cv2s_random_generator():
    # cv2.fitEllipse jitters collinear points with cv2's thread-global generator: its answer depends on
    # the calls before it (a second replay in one process saw other ellipses than the first)
    masks = _lines()
    inst = Instances.from_crops(masks, np.zeros((len(masks), 2), np.int32), (700, 900))
    runs = []
    for seed in (0, 1, 12345):
        cv2.setRNGSeed(seed)
        s = shape_features(inst)
        runs.append((s.major.copy(), s.minor.copy(), s.angle.copy()))
        for m in masks[:3]:
            c = outer_contour(m)
            assert collinear(c)
            ext = float(np.ptp(c, axis=0).max() + 1)
            assert ellipse_features(c) == (ext, ext, 0.0)  # the degenerate fit's circle, every time
    for r in runs[1:]:
        for a, b in zip(runs[0], r, strict=True):
            assert np.array_equal(a, b)


def test_packed_fit_leaves_straight_lines_to_the_reference():
    lines = [outer_contour(m) for m in _lines()]
    contours = _contours(3, 20) + lines
    _, _, _, ok = ellipse_fit_packed(Packed.of(contours))  # a slanted line made the batched solve singular
    assert not ok[-len(lines) :].any()
    assert ok[: -len(lines)].any()


def test_packed_line_test_is_the_exact_one_far_from_the_origin():
    # the batch screens with its float scatter determinant; lines (float32 centring far from 0) and strokes
    # one pixel off a line must get the exact test's answer
    rng = np.random.default_rng(4)
    contours, truth = [], []
    for i in range(200):
        n = int(rng.integers(6, 400))
        step = rng.integers(-7, 8, 2)
        step[0] = step[0] or 1
        pts = (np.arange(n)[:, None] * step + rng.integers(-3000, 3000, 2)).astype(np.int32)
        if i % 2:
            pts[int(rng.integers(1, n - 1))] += np.array([0, 1], np.int32)  # a bump: no longer a line
        contours.append(pts)
        truth.append(collinear(pts))
    contours += _contours(2, 40)
    truth += [collinear(c) for c in contours[200:]]
    _, _, _, ok = ellipse_fit_packed(Packed.of(contours))
    assert any(truth) and not all(truth)
    assert not ok[np.array(truth)].any()
    assert ok[200:][~np.array(truth[200:])].any()


def test_solve_checked_drops_an_exactly_singular_system():
    from tracking.shape_batch import _solve_checked

    mat = np.stack([np.eye(3) * 2.0, np.zeros((3, 3)), np.eye(3)])
    rhs = np.ones((3, 3))
    ok = np.ones(3, bool)
    sol = _solve_checked(mat, rhs, ok)
    assert ok.tolist() == [True, False, True]
    assert np.allclose(sol[0], 0.5) and np.allclose(sol[2], 1.0)


def test_solve_checked_drops_an_exactly_singular_system_and_solves_the_rest():
    from tracking.shape_batch import _solve_checked

    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 4, 4))
    mat = a @ a.transpose(0, 2, 1) + 4 * np.eye(4)  # SPD
    mat[1] = np.outer(np.ones(4), np.ones(4))  # rank 1: np.linalg.solve raises on the whole batch
    rhs = rng.normal(size=(3, 4))
    ok = np.ones(3, bool)
    sol = _solve_checked(mat.copy(), rhs, ok)
    np.testing.assert_array_equal(ok, [True, False, True])
    for i in (0, 2):
        np.testing.assert_allclose(sol[i], np.linalg.solve(mat[i], rhs[i]))
