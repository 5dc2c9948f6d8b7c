"""The batched shape kernels against their per-plant references."""

import cv2
import numpy as np
import pytest

from tracking.instances import Instances
from tracking.shape import (
    ANGLE_DIVISOR_DEG,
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
        if np.ptp(c, axis=0).min() < 2:
            continue  # a straight line: cv2 perturbs it with its random generator, so no two calls agree
        major, minor, theta = ellipse_features(c)
        assert (s.major[i], s.minor[i], s.angle[i]) == (major, minor, theta / ANGLE_DIVISOR_DEG)
        assert s.perimeter[i] == (cv2.arcLength(c.reshape(-1, 1, 2), True) if len(c) > 1 else 0.0)


def test_packed_perimeter_of_odd_contours():
    contours = [np.zeros((0, 2), np.int32), np.array([[3, 4]], np.int32), np.array([[0, 0], [5, 5], [9, 0]], np.int32)]
    got = perimeter_packed(Packed.of(contours))
    assert got[0] == 0.0 and got[1] == 0.0
    assert got[2] == cv2.arcLength(contours[2].reshape(-1, 1, 2), True)
