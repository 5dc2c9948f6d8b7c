"""The batched shape kernels against their per-plant references."""

import cv2
import numpy as np
import pytest

from tracking.instances import Instances
from tracking.shape import fourier_descriptors, outer_contour, pixel_moments, shape_features
from tracking.shape_batch import Packed, fourier_descriptors_packed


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
