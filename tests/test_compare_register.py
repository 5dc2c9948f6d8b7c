"""Registration of plant maps: exact fits, periodic rows, long fields, different fields."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.compare.register import (
    RegistrationConfig,
    Similarity,
    covered,
    fit_similarity,
    register,
    tf_inverse,
    verdict,
)
from replay.simulate.plants import layout


def _field(seed: int, length: float) -> np.ndarray:
    rng = np.random.Generator(np.random.PCG64(seed))
    return np.array([(a, c) for _r, a, c in layout(rng, "rosette", 0.0, length)])


def test_fit_similarity_is_exact_without_noise():
    pts = np.random.default_rng(1).normal(size=(10, 2))
    tf = Similarity(1.02, np.deg2rad(4.0), (0.3, -0.1))
    est = fit_similarity(pts, tf.apply(pts))
    assert est.scale == pytest.approx(1.02) and est.angle == pytest.approx(np.deg2rad(4.0))
    assert np.allclose(est.t, (0.3, -0.1))
    assert np.allclose(tf_inverse(tf).apply(tf.apply(pts)), pts)
    assert fit_similarity(pts, tf.apply(pts), similarity=False).scale == 1.0


@pytest.mark.parametrize("shift", [0.45, -0.37, 0.21])  # more than a plant spacing, and exactly one
def test_along_offset_comes_from_the_irregular_parts(shift):
    field = _field(3, 5.0)
    rng = np.random.default_rng(2)
    true = Similarity(1.005, np.deg2rad(-2.0), (shift, 0.03))
    # the second pass: the same plants less a few (died), 4 mm of noise, seen from its own frame
    keep = rng.random(len(field)) > 0.03
    src = tf_inverse(true).apply(field[keep]) + rng.normal(0, 0.004, (int(keep.sum()), 2))
    r = register(src, field)
    err = np.hypot(*(r.transform.apply(src) - true.apply(src)).T)
    assert err.max() < 0.01
    assert r.inlier_share > 0.9 and r.inliers > r.runner_up


def test_long_field_of_500_plants():
    field = _field(5, 52.0)
    true = Similarity(0.99, np.deg2rad(2.5), (-0.4, 0.02))
    src = tf_inverse(true).apply(field) + np.random.default_rng(0).normal(0, 0.005, field.shape)
    r = register(src, field)
    assert np.hypot(*(r.transform.apply(src) - true.apply(src)).T).max() < 0.01
    assert r.inliers > 0.95 * len(field)


@pytest.mark.parametrize("seeds", [(1, 2), (3, 4), (5, 6), (7, 8)])
def test_different_fields_agree_no_better_than_chance(seeds):
    a, b = _field(seeds[0], 5.0), _field(seeds[1], 5.0)
    r = register(b, a)
    why = verdict(r, RegistrationConfig())
    assert why is not None and f"of {r.overlap} plants" in why
    assert r.lift < RegistrationConfig().min_lift


def _weeds(rng: np.random.Generator, pts: np.ndarray, share: float) -> np.ndarray:
    n = int(share * len(pts))
    return np.stack([rng.uniform(pts[:, 0].min(), pts[:, 0].max(), n), rng.uniform(-0.4, 0.4, n)], 1)


@pytest.mark.parametrize("weeds", [(2.0, 0.0), (0.0, 2.0), (0.8, 0.8)])
def test_weedy_passes_register(weeds):
    """Weeds beside the crop in one pass or both (as many as ``weeds`` x the crop): a small share of the
    plants agrees, but far beyond chance."""
    field = _field(3, 5.0)
    rng = np.random.default_rng(4)
    true = Similarity(1.0, np.deg2rad(1.5), (0.3, -0.02))
    src = tf_inverse(true).apply(field) + rng.normal(0, 0.004, field.shape)
    src = np.concatenate([src, _weeds(rng, src, weeds[0])])
    dst = np.concatenate([field, _weeds(rng, field, weeds[1])])
    r = register(src, dst)
    assert verdict(r, RegistrationConfig()) is None, r
    assert np.hypot(*(r.transform.apply(src) - true.apply(src)).T).max() < 0.01
    if min(weeds) > 0:
        assert r.inlier_share < 0.75  # the old rule (75 % of the plants where both looked) refused these


def test_covered_is_the_span_along_the_rows():
    ref = np.array([[0.0, -0.1], [1.0, -0.1], [0.0, 0.1], [1.0, 0.1]])
    pts = np.array([[0.5, 0.0], [1.5, 0.0], [0.5, 0.5]])
    assert covered(pts, ref).tolist() == [True, False, False]
