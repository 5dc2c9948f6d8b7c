"""Crop rows: fitted from plant positions with a tilt and a yaw-drift curve; weeds off-row; no rows -> all crop."""

from __future__ import annotations

import numpy as np
import pytest

from tracking.online_rows import OnlineRows
from tracking.rowplants import crowded, lonely, merged_slack, small_at_taken_place, undersized
from tracking.rows import OFF_ROW, RowConfig, RowCues, fit_rows, label_rows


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


HALF_VIEW_M = 0.567  # half the image width on the ground (810 px at 1.4 mm)


def _cues(across, area=None, camera=0.0):
    """What a camera centred over ``camera`` sees: at the lateral edge beyond 0.5 m, lateral -1..1, area."""
    lateral = (np.asarray(across) - camera) / HALF_VIEW_M
    area = np.full(lateral.size, 2000.0) if area is None else np.asarray(area, np.float64)
    return RowCues((np.abs(lateral) > 0.5 / HALF_VIEW_M).astype(float), lateral, area)


def _neighbours(rng, slope=0.0, curve=0.0, length=3.0, across=0.56):
    """The next beds' outer rows, at both lateral edges of the view: (along, across)."""
    a = np.r_[np.arange(0.1, length, 0.2), np.arange(0.05, length, 0.2)] + rng.normal(0, 0.01, 30)
    side = np.r_[np.full(15, -1.0), np.full(15, 1.0)]
    return a, side * across + slope * a + curve * a**2 + rng.normal(0, 0.008, 30)


@pytest.mark.parametrize(("slope", "curve"), [(0.0, 0.0), (0.06, 0.0), (0.0, 0.012)])
def test_neighbouring_beds_at_the_edges_are_no_rows(slope, curve):
    rng = np.random.default_rng(7)
    along, across, row = _bed(rng, slope, curve)
    na, nc = _neighbours(rng, slope, curve)
    a, c = np.r_[along, na], np.r_[across, nc]
    w = np.r_[np.full(along.size, 20), np.full(na.size, 25)]  # seen as often as the bed's plants
    fit = fit_rows(a, c, w, cues=_cues(c))
    assert fit.found and fit.n_rows == 2
    np.testing.assert_array_equal(label_rows(fit, along, across).row, row)
    assert not label_rows(fit, na, nc).crop.any()
    # without the edge flags, the lateral position alone rules them out
    cues = _cues(c)
    fit = fit_rows(a, c, w, cues=RowCues(np.zeros(c.size), cues.lateral, cues.area))
    assert fit.n_rows == 2 and not label_rows(fit, na, nc).crop.any()


def test_without_cues_the_regularly_spaced_pair_is_the_bed():
    rng = np.random.default_rng(8)
    along, across, _ = _bed(rng)
    na, nc = _neighbours(rng, across=0.50)  # a row gap of 0.365 m to the bed's rows, not 0.27 m
    fit = fit_rows(np.r_[along, na], np.r_[across, nc], np.r_[np.full(along.size, 20), np.full(na.size, 8)])
    assert fit.n_rows == 2 and np.allclose(np.sort(fit.intercepts), [-0.135, 0.135], atol=0.01)


def test_a_row_of_small_plants_or_off_centre_is_not_the_beds():
    rng = np.random.default_rng(9)
    along, across, _ = _bed(rng)
    # a line of small weeds in the furrow, at the bed's own row spacing beyond row 1 (0.405 m)
    wa = np.sort(rng.uniform(0, 3, 12))
    wc = 0.405 + rng.normal(0, 0.006, 12)
    a, c = np.r_[along, wa], np.r_[across, wc]
    area = np.r_[np.full(along.size, 2000.0), np.full(wa.size, 300.0)]
    w = np.full(a.size, 20)
    fit = fit_rows(a, c, w, cues=_cues(c, area))
    assert fit.n_rows == 2 and not label_rows(fit, wa, wc).crop.any()
    # as big as the crop and nearly at the bed's row spacing, but near the image's lateral edge
    wc = 0.45 + rng.normal(0, 0.006, 12)
    c = np.r_[across, wc]
    fit = fit_rows(a, c, w, cues=_cues(c))
    assert fit.n_rows == 2 and not label_rows(fit, wa, wc).crop.any()
    assert fit_rows(a, c, w).n_rows == 3  # without cues it would pass for a third row


def test_three_row_bed_and_the_set_covering_the_centre():
    rng = np.random.default_rng(10)
    along, across = [], []
    for c in (-0.25, 0.0, 0.25):
        a = np.sort(rng.uniform(0, 3, 14))
        along.append(a)
        across.append(c + rng.normal(0, 0.008, 14))
    a, c = np.concatenate(along), np.concatenate(across)
    fit = fit_rows(a, c, np.full(a.size, 20), cues=_cues(c))
    assert fit.n_rows == 3
    # a lone row off to one side (a bed's row, the others unseen) is still a row
    one = np.abs(c - 0.25) < 0.05
    fit = fit_rows(a[one], c[one], np.full(one.sum(), 20), cues=_cues(c[one]))
    assert fit.n_rows == 1


def test_weeds_crowding_a_row_beside_it_do_not_hide_it():
    rng = np.random.default_rng(11)
    along, across, row = _bed(rng, n=30, length=6.0)
    # dense weeds 5-10 cm beside row 1, as many sightings: its flank contrast is under min_contrast
    wa = rng.uniform(0, 6.0, 16)
    wc = 0.135 + np.where(rng.random(16) < 0.5, -1, 1) * rng.uniform(0.055, 0.095, 16)
    a, c = np.r_[along, wa], np.r_[across, wc]
    area = np.r_[np.full(along.size, 2000.0), np.full(wa.size, 500.0)]
    fit = fit_rows(a, c, np.full(a.size, 20), cues=_cues(c, area))
    assert fit.found and fit.n_rows == 2
    np.testing.assert_array_equal(label_rows(fit, along, across).row, row)


def test_edge_only_sightings_and_broadcast_with_cues_find_no_rows():
    rng = np.random.default_rng(12)
    na, nc = _neighbours(rng)
    fit = fit_rows(na, nc, np.full(na.size, 20), cues=_cues(nc))
    assert not fit.found and "inside the view" in fit.reason
    a, c = rng.uniform(0, 3, 80), rng.uniform(-0.4, 0.4, 80)
    assert not fit_rows(a, c, cues=_cues(c)).found


def test_online_rows_skip_the_neighbouring_beds():
    rng = np.random.default_rng(13)
    along, across, _ = _bed(rng)
    na, nc = _neighbours(rng)
    a, c = np.r_[along, na], np.r_[across, nc]
    ids = np.arange(1, a.size + 1)
    cues = _cues(c)
    online = OnlineRows(RowConfig(), refit_every=5)
    for _ in range(5):
        online.update(ids, np.stack([a, c], axis=1), cues.edge > 0, cues.lateral, cues.area)
    assert online.fit.found and online.fit.n_rows == 2
    crop = online.is_crop(ids, np.zeros((ids.size, 2)))
    assert crop[: along.size].all() and not crop[along.size :].any()


def test_crowded_keeps_the_biggest_plant_of_a_place():
    along = np.array([0.0, 0.2, 0.23, 0.4, 0.6, 0.61, 0.62, 0.8, 0.1, 0.12])
    row = np.array([0, 0, 0, 0, 0, 0, 0, 0, 1, -1])
    size = np.array([10.0, 5.0, 9.0, 10.0, 3.0, np.nan, 8.0, 10.0, 10.0, 10.0])
    out = crowded(along, row, size, 0.4, 0.05)
    assert out.tolist() == [False, True, False, False, True, True, False, False, False, False]
    assert not crowded(along, row, size, 0.0, 0.05).any()


def test_lonely_is_a_small_plant_in_an_empty_place_of_its_row():
    along = np.array([0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 0.45, 0.1])
    row = np.array([0, 0, 0, 0, 0, 0, 0, 1])
    crop = np.array([True, True, True, False, True, True, False, False])
    out = lonely(along, row, crop, 0.4, 0.05)
    # 0.6 fills the row's gap (0.4 -> 0.8); 0.45 stands beside a crop plant; row 1 has no spacing to go by
    assert out.tolist() == [False, False, False, True, False, False, False, False]
    assert not lonely(along, row, crop, 0.0, 0.05).any()


def test_small_at_taken_place_is_undersized_and_not_lonely():
    along = np.array([0.0, 0.2, 0.4, 0.8, 1.0, 1.2, 0.45, 0.6])
    row = np.zeros(8, np.int64)
    area = np.array([10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 2.0, 2.0])
    out = small_at_taken_place(area, along, row, np.ones(8, bool), 0.4, 0.4, 0.05)
    # both small ones are undersized; 0.45 stands beside a crop plant, 0.6 in the row's gap: lonely
    assert out.tolist() == [False] * 6 + [True, False]
    # the places taken given (0, 0.4, 0.8: spacing 0.4), 0.6 is near enough to one of them
    taken = np.array([True, False, True, True, False, False, False, False])
    out = small_at_taken_place(area, along, row, taken, 0.4, 0.4, 0.05, taken)
    assert out.tolist() == [False] * 6 + [True, True]


def test_online_rows_refit_on_the_tracks_seen_last_so_a_long_drive_costs_the_same():
    """Over ``recent`` tracks the refit uses the latest seen: rows that moved across (the next pass of a long
    drive) are found where the robot is now, not where it was an hour ago."""
    rng = np.random.default_rng(3)
    rows = OnlineRows(refit_every=10**9, recent=200)
    for offset, start in ((0.0, 1), (0.4, 1001)):  # 1000 old plants, then 150 at rows 0.4 m further across
        n = 1000 if offset == 0.0 else 150
        ids = np.arange(start, start + n)
        along = np.arange(n) * 0.13
        across = offset + np.where(ids % 2, 0.15, -0.15) + rng.normal(0, 0.005, n)
        for _ in range(3):
            rows.update(ids, np.stack([along, across], 1))
    fit = rows.refit()
    assert fit.found
    lab = label_rows(fit, np.array([1.0, 1.0]), np.array([0.55, 0.15]))
    assert lab.crop.tolist() == [True, False]  # the new pass's row is crop, the old pass's place is not
    small = OnlineRows(refit_every=10**9)  # a drive under `recent` tracks: every track, as before
    ids = np.arange(1, 41)
    xy = np.stack([np.arange(40) * 0.13, np.where(ids % 2, 0.15, -0.15)], 1)
    for _ in range(3):
        small.update(ids, xy)
    _, mean, n = small.positions()
    got, want = small.refit(), fit_rows(mean[:, 0], mean[:, 1], n, small.cfg, small.cues())
    assert got.found and np.array_equal(got.intercepts, want.intercepts) and np.array_equal(got.curves, want.curves)


def test_crowded_between_plants_never_seen_complete_keeps_the_one_seen_most():
    # a plant entering the view at the end of the pass in two pieces, neither ever complete (sizes unknown):
    # the piece seen in three frames is the plant, the sliver seen once beside it is not
    along = np.array([0.0, 0.2, 0.4, 0.6, 0.6005, 0.6015])
    row = np.zeros(6, np.int64)
    size = np.array([10.0, 10.0, 10.0, np.nan, np.nan, np.nan])
    seen = np.array([900.0, 900.0, 900.0, 40.0, 700.0, np.nan])
    assert crowded(along, row, size, 0.4, 0.05, seen).tolist() == [False, False, False, True, False, True]
    assert crowded(along, row, size, 0.4, 0.05).tolist() == [False, False, False, False, True, True]


def test_a_crop_plant_with_a_weed_merged_into_its_mask_stays_on_its_row():
    # heading plants of ~26,000 px on a row at across 0; a blob of 36,800 px (a plant with a weed touching it,
    # one mask) 5.2 cm off the row; a weed of crop size and a small weed as far off: weeds
    along = np.arange(8) * 0.25
    across = np.array([0.0] * 5 + [0.052] * 3)
    area = np.array([26000.0, 25000, 27000, 26500, 25500, 36800, 26100, 3000])
    fit = fit_rows(along[:5], across[:5], cfg=RowConfig(min_plants=4))
    plain = label_rows(fit, along, across)
    slack = merged_slack(area, plain.crop, 0.0014)
    assert (slack[:5] < 0.006).all() and slack[6] < 0.001 and slack[7] == 0.0  # at most a little bigger: mm
    assert 0.03 < slack[5] < 0.06  # 10,800 px of weed at the rim of a 15 cm blob
    lab = label_rows(fit, along, across, RowConfig(), slack)
    assert lab.crop.tolist() == [True] * 6 + [False, False]
    assert not plain.crop[5] and merged_slack(area, plain.crop, 0.0014, 0.0).sum() == 0.0


def test_slope_search_in_chunks_scores_as_one_block():
    """The row fit's slope search holds a few slopes at a time (memory of a long drive): the chunk changes nothing."""
    from tracking.rows import _best_slope

    rng = np.random.default_rng(5)
    along, across, _ = _bed(rng, 0.06, 0.0, n=400, length=40.0)
    da, w = along - np.median(along), rng.uniform(1, 30, along.size)
    whole = _best_slope(across, da, w, RowConfig(), cells=1 << 40)
    assert whole[0] == pytest.approx(0.06, abs=0.01)
    for cells in (1, 999, 5_000):
        part = _best_slope(across, da, w, RowConfig(), cells=cells)
        assert part[:2] == whole[:2]
        np.testing.assert_array_equal(part[2], whole[2])
