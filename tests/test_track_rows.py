"""Crop rows: fitted from plant positions with a tilt and a yaw-drift curve; weeds off-row; no rows -> all crop."""

from __future__ import annotations

import numpy as np
import pytest

from tracking.rows import OFF_ROW, OnlineRows, RowConfig, fit_rows, label_rows, undersized


def _bed(rng, slope=0.0, curve=0.0, n=15, gap=0.27, length=3.0):
    """Two rows of plants along ``length`` m, tilted by ``slope`` and bent by ``curve`` (yaw drift)."""
    along, across, row = [], [], []
    for r, c in enumerate((-gap / 2, gap / 2)):
        a = np.sort(rng.uniform(0, length, n))
        along.append(a)
        across.append(c + slope * a + curve * a**2 + rng.normal(0, 0.008, n))
        row.append(np.full(n, r))
    return np.concatenate(along), np.concatenate(across), np.concatenate(row)


@pytest.mark.parametrize(("slope", "curve"), [(0.0, 0.0), (0.08, 0.0), (-0.05, 0.012), (0.0, -0.015)])
def test_rows_with_tilt_and_drift_label_crop_and_weeds(slope, curve):
    rng = np.random.default_rng(3)
    along, across, row = _bed(rng, slope, curve)
    # weeds: in the furrows outside the rows and midway between them
    wa = rng.uniform(0, 3.0, 6)
    wc = np.array([-0.30, 0.30, 0.0, 0.0, -0.28, 0.29]) + slope * wa + curve * wa**2
    fit = fit_rows(np.r_[along, wa], np.r_[across, wc], np.r_[np.full(along.size, 20), np.full(6, 5)])
    assert fit.found and fit.n_rows == 2
    lab = label_rows(fit, along, across)
    assert lab.crop.all()
    np.testing.assert_array_equal(lab.row, row)  # row 0 has the smaller across
    assert np.nanmax(np.abs(lab.row_offset_m)) < 0.03
    weeds = label_rows(fit, wa, wc)
    assert not weeds.crop.any() and (weeds.row == OFF_ROW).all()


def test_single_plant_and_broadcast_find_no_rows():
    rng = np.random.default_rng(5)
    one = fit_rows(np.array([0.4]), np.array([0.1]))
    assert not one.found and "fewer than" in one.reason
    a, c = rng.uniform(0, 3, 60), rng.uniform(-0.4, 0.4, 60)
    spread = fit_rows(a, c)
    assert not spread.found
    lab = label_rows(spread, a, c)
    assert lab.crop.all() and np.isnan(lab.row_offset_m).all()


def test_unknown_position_is_crop():
    rng = np.random.default_rng(1)
    along, across, _ = _bed(rng)
    fit = fit_rows(along, across)
    lab = label_rows(fit, np.array([np.nan, 1.0]), np.array([np.nan, 0.0]))
    assert lab.crop.tolist() == [True, False]


def test_online_rows_crop_until_found_then_skip_off_row():
    rng = np.random.default_rng(2)
    along, across, _ = _bed(rng, slope=0.04)
    ids = np.arange(1, along.size + 1)
    online = OnlineRows(RowConfig(), refit_every=5)
    weed = np.array([[1.5, 0.0 + 0.04 * 1.5]])
    assert online.is_crop(np.array([999]), weed).all()  # nothing fitted yet: crop
    for _ in range(5):  # five frames seeing every plant
        online.update(ids, np.stack([along, across], axis=1))
    assert online.fit.found
    assert online.is_crop(ids, np.zeros((ids.size, 2))).all()  # stored means, not the given positions
    assert not online.is_crop(np.array([999]), weed).any()


def test_config_checks():
    with pytest.raises(ValueError):
        RowConfig(tolerance_m=0.2, min_row_gap_m=0.1)


def test_undersized_on_row_against_the_row_plants_median():
    area = np.array([30.0, 28.0, 33.0, 9.0, np.nan, 5.0])
    crop = np.array([True, True, True, True, True, False])
    assert undersized(area, crop, 0.4).tolist() == [False, False, False, True, False, True]
    assert not undersized(area, crop, 0.0).any()
    assert not undersized(np.full(3, np.nan), np.ones(3, bool), 0.4).any()


def test_a_weed_in_many_pieces_makes_no_row():
    rng = np.random.default_rng(4)
    along, across, _ = _bed(rng, n=8, length=1.6)
    # one weed midway between the rows, tracked as six pieces, each seen often, plus a second one
    wa = np.r_[np.full(6, 0.8) + rng.normal(0, 0.004, 6), 1.2]
    wc = np.r_[rng.normal(0.0, 0.004, 6), 0.01]
    fit = fit_rows(np.r_[along, wa], np.r_[across, wc], np.r_[np.full(along.size, 9), np.full(7, 9)])
    assert fit.found and fit.n_rows == 2
