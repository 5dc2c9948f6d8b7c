"""Shape features and matching costs on tiny hand-made inputs."""

import cv2
import numpy as np
import pytest

from tracking.costs import (
    assign,
    combined_cost,
    cosine_distance_matrix,
    gate,
    giou_matrix,
    position_cost,
)
from tracking.instances import Instances
from tracking.kalman import BoxKalman
from tracking.shape import ellipse_features, fourier_descriptors, outer_contour, shape_features, shape_vectors


def _ellipse(h=400, w=400, center=(200, 200), axes=(90, 30), angle=0.0):
    m = np.zeros((h, w), np.uint8)
    cv2.ellipse(m, center, axes, angle, 0, 360, 1, -1)
    return m.astype(bool)


def _star(h=400, w=400, center=(200, 200), r0=80, amp=0.3, lobes=5, egg=0.0):
    phi = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    r = r0 * (1 + amp * np.cos(lobes * phi) + egg * np.cos(phi))
    pts = np.stack([center[0] + r * np.cos(phi), center[1] + r * np.sin(phi)], 1).round().astype(np.int32)
    m = np.zeros((h, w), np.uint8)
    cv2.fillPoly(m, [pts], 1)
    return m.astype(bool)


def test_circle_fd_is_about_zero_when_normalised_by_the_mean_radius():
    for r in (20, 60, 120):
        m = np.zeros((300, 300), np.uint8)
        cv2.circle(m, (150, 150), r, 1, -1)
        c = outer_contour(m.astype(bool))
        assert np.all(fourier_descriptors(c, 5, floor=1.0) < 0.02), r
        # the paper's |Γk| / |Γ1| is undefined for a circle (Γ1 = 0): the floor keeps it finite
        assert np.all(np.isfinite(fourier_descriptors(c, 5)))


def test_star_fd_peaks_at_its_lobe_count():
    for lobes in (3, 4, 6):
        fd = fourier_descriptors(outer_contour(_star(lobes=lobes)), 6)  # FD_i = |Γ_{i+1}| / |Γ1|
        assert np.argmax(fd) == lobes - 2, (lobes, fd)


def test_fd_is_invariant_to_scale_shift_and_rotation():
    shapes = [
        _star(r0=60, lobes=4, amp=0.25),
        _star(r0=120, lobes=4, amp=0.25, center=(190, 210)),
        np.ascontiguousarray(np.rot90(_star(r0=60, lobes=4, amp=0.25))),
    ]
    by_radius = np.array([fourier_descriptors(outer_contour(m), 5, floor=1.0) for m in shapes])
    assert by_radius[0, 2] > 0.1  # |Γ4| / |Γ0| ≈ 0.25 / 2 for four lobes of amplitude 0.25
    assert np.allclose(by_radius[1:], by_radius[0], rtol=0.1, atol=0.01)
    # the paper's |Γk| / |Γ1|: Γ1 is tiny (pixel noise), so only the direction is stable, which is what
    # the cosine distance looks at
    paper = np.array([fourier_descriptors(outer_contour(m), 5) for m in _eggs()])
    assert np.all(cosine_distance_matrix(paper[:1], paper[1:]) < 0.05)


def _eggs():
    """One asymmetric shape (Γ1 clearly > 0) at two scales and turned by 90°."""
    out = []
    for r0, turn in ((50, False), (110, False), (50, True)):
        m = np.zeros((400, 400), np.uint8)
        cv2.ellipse(m, (200, 200), (r0, int(r0 * 0.6)), 0, 0, 360, 1, -1)
        cv2.circle(m, (200 + int(r0 * 0.9), 200), int(r0 * 0.35), 1, -1)  # a bump on one side only
        m = m.astype(bool)
        out.append(np.ascontiguousarray(np.rot90(m)) if turn else m)
    return out


def test_ellipse_ratio_and_angle():
    major, minor, theta = ellipse_features(outer_contour(_ellipse(axes=(90, 30), angle=30)))
    assert major / minor == pytest.approx(3.0, rel=0.03)
    assert theta == pytest.approx(30.0, abs=1.0)
    _, _, theta2 = ellipse_features(outer_contour(_ellipse(axes=(30, 90), angle=30)))
    assert theta2 == pytest.approx(120.0, abs=1.0)  # the major axis is now perpendicular


def test_shape_features_fields_and_completeness():
    masks = [_ellipse(center=(200, 200), axes=(60, 40)), _ellipse(center=(200, 30), axes=(60, 40))]
    inst = Instances.from_full_masks(masks)
    s = shape_features(inst, n_fd=3, edge_margin_px=2)
    assert s.fd.shape == (2, 3)
    assert s.complete.tolist() == [True, False]  # the second touches the top edge
    assert s.ratio[0] == pytest.approx(1.5, rel=0.03)
    assert s.area[0] == pytest.approx(np.pi * 60 * 40, rel=0.02)
    a, b = 60, 40  # Ramanujan's ellipse perimeter; the pixel contour runs ~5 % longer
    assert s.perimeter[0] == pytest.approx(np.pi * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b))), rel=0.08)
    assert np.allclose(s.centroid[0], (200, 200), atol=0.5)
    assert shape_vectors(s).shape == (2, 5)
    assert shape_vectors(s, use_contour=False).shape == (2, 2)
    assert shape_vectors(s, use_blob=False).shape == (2, 3)


def test_shape_features_of_nothing():
    s = shape_features(Instances.empty((100, 100)))
    assert len(s) == 0 and s.fd.shape == (0, 5)


def test_giou_of_known_boxes():
    a = np.array([[0, 0, 10, 10]], float)
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 0, 30, 10], [0, 0, 5, 5]], float)
    g = giou_matrix(a, b)[0]
    assert g[0] == pytest.approx(1.0)
    assert g[1] == pytest.approx(50 / 150)  # IoU 1/3, enclosing box = union
    assert g[2] == pytest.approx(0 - (300 - 200) / 300)  # disjoint: negative
    assert g[3] == pytest.approx(0.25)
    assert giou_matrix(a, np.array([[1000, 1000, 1010, 1010]]))[0, 0] < -0.95
    assert np.allclose(position_cost(a, b), -g)
    assert giou_matrix(np.zeros((0, 4)), b).shape == (0, 4)


def test_cosine_distance_signs():
    a = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    b = np.array([[2.0, 0.0], [0.0, 3.0], [-1.0, 0.0]])
    d = cosine_distance_matrix(a, b)
    assert d[0, 0] == pytest.approx(0.0)
    assert d[0, 1] == pytest.approx(1.0)
    assert d[0, 2] == pytest.approx(2.0)
    assert d[1, 0] == pytest.approx(1 - 1 / np.sqrt(2))
    assert np.all(d[2] == 1.0)


def test_combined_cost_and_gate():
    ds = np.array([[0.05, 0.05], [0.05, 0.2]])
    dp = np.array([[-1.0, 0.5], [0.0, -1.0]])
    c = combined_cost(ds, dp, np.array([1.0, 0.0]))
    assert np.allclose(c, [[0.0, 0.075], [0.05, 0.2]])
    assert gate(c, dp, 0.1, 0.4).tolist() == [[True, False], [True, False]]


def test_assign_drops_gated_pairs():
    cost = np.array([[0.01, 0.5], [0.02, 0.9]])
    allowed = cost < 0.1
    r, c = assign(cost, allowed)
    assert list(zip(r.tolist(), c.tolist(), strict=True)) in ([(0, 0)], [(1, 0)])
    assert r.size == 1
    r, c = assign(np.zeros((0, 3)), np.zeros((0, 3), bool))
    assert r.size == 0
    r, c = assign(np.array([[0.5]]), np.array([[False]]))  # the only pair is gated: chosen, then dropped
    assert r.size == 0 and c.size == 0


def test_kalman_learns_constant_velocity():
    kf = BoxKalman()
    rows = kf.add(np.array([[0, 0, 10, 10], [100, 200, 140, 230]], float))
    for t in range(1, 15):
        kf.predict(rows)
        kf.update(rows, np.array([[0, 5 * t, 10, 10 + 5 * t], [100 - 2 * t, 200, 140 - 2 * t, 230]], float))
    pred = kf.predict(rows)
    assert np.allclose(pred, [[0, 75, 10, 85], [70, 200, 110, 230]], atol=0.5)
    assert np.allclose(kf.velocity(rows), [[0, 5], [-2, 0]], atol=0.1)


def test_gain_matching_does_not_trade_a_good_match_for_two_poor_ones():
    # tracks T1, T2 (T2's plant is not among these detections); detections d1 (T1's plant) and dn (a new
    # plant next to it): d1-T1 is a perfect match, while d1-T2 and dn-T1 are poor but under the gate
    cost = np.array([[0.0, 0.06], [0.06, 0.5]])
    allowed = cost < 0.1
    r, c = assign(cost, allowed)  # the most matches: both poor ones
    assert sorted(zip(r.tolist(), c.tolist(), strict=True)) == [(0, 1), (1, 0)]
    r, c = assign(cost, allowed, unmatched_cost=0.1)  # the best total: the perfect one alone
    assert list(zip(r.tolist(), c.tolist(), strict=True)) == [(0, 0)]
