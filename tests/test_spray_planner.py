"""Spray planning: a plant is crop by where it is, not by where its track began; the first frame's plants."""

from __future__ import annotations

import numpy as np

from replay.geometry import SprayConfig
from replay.stages.spray import SprayPlanner
from tests.replay_fakes import H, pass_frames
from tracking.rowplants import off_line_at_place
from tracking.rows import RowConfig

GSD_M = 0.003  # 3 mm/px: the fake image's two rows lie 0.3 m apart


def _field() -> np.ndarray:
    """Two rows of plants (image x 40 and 140 px), 40 px (0.12 m) apart along them."""
    along = 200.0 + 40.0 * np.arange(14)
    return np.concatenate([np.stack([np.full(14, x), along + 20.0 * r], 1) for r, x in enumerate((40.0, 140.0))])


def _sprayed(frames: list, late: int | None = None, shift_m: float = 0.0) -> set[int]:
    """Plant IDs sprayed; plant ``late``'s sightings while cut by the image edge lie ``shift_m`` off across."""
    planner = SprayPlanner(SprayConfig(nozzle_row_px=180.0), gsd_mm=GSD_M * 1000, rows=RowConfig())
    out = set()
    for tf in frames:
        if late is not None:
            k = np.flatnonzero((tf.plant_ids == late) & ~tf.shape.complete & (tf.shape.centroid[:, 1] < H / 2))
            tf.field_xy[k, 1] += shift_m
        out |= {e.plant_id for e in planner.update(tf)}
    return out


def _frames() -> list:
    return pass_frames(_field(), np.arange(75) * 12.0, with_motion=True, gsd_m=GSD_M)


def test_every_row_plant_crossing_the_line_is_sprayed():
    frames = _frames()
    crossing = {int(p) for tf in frames for p, y in zip(tf.plant_ids, tf.shape.centroid[:, 1], strict=True)
                if y >= 180.0}  # fmt: skip
    assert len(crossing) >= 24
    assert _sprayed(frames) == crossing


def test_a_track_that_began_off_the_row_is_sprayed_once_it_is_seen_whole_on_it():
    # the plant's first sightings, cut by the top edge, were placed 0.4 m off its row (a weed it began on, a
    # misplaced cap): by its mean position so far it is off the row, by its complete sightings on it
    frames = _frames()
    late = 20
    entering = [(tf.plant_ids == late) & ~tf.shape.complete & (tf.shape.centroid[:, 1] < H / 2) for tf in frames]
    assert 1 <= sum(int(e.sum()) for e in entering) <= 3  # a few sightings of its cap at the top edge
    assert late in _sprayed(frames, late, shift_m=0.4)


def test_a_leaf_sized_track_off_the_row_is_not_sprayed_for_its_recent_positions():
    # the same track, but leaf-sized next to the plants sprayed so far: a piece cut off a plant, not crop
    frames = _frames()
    late = 20
    for tf in frames:
        tf.shape.area[tf.plant_ids == late] = 20.0
    assert late not in _sprayed(frames, late, shift_m=0.4)


def test_a_plant_straddling_the_line_in_the_first_frame_is_sprayed_there():
    # driving forward from a start with plant 1 just past the row-100 line (3 px, a quarter of its radius) and
    # plant 2 well past it (30 px): the first reaches the boom, the second has left it
    plants = np.array([[50.0, 17.0], [130.0, -10.0]])
    planner = SprayPlanner(SprayConfig(nozzle_row_px=100.0), gsd_mm=1.4)
    events = [e for tf in pass_frames(plants, np.arange(10) * 5.0) for e in planner.update(tf)]
    assert [(e.plant_id, e.frame) for e in events] == [(1, 0)]


def _two_rows(step: float, start: float, n: int) -> np.ndarray:
    """Two rows of plants (image x 40 and 140 px), ``step`` px apart along them from ``start``."""
    along = start + step * np.arange(n)
    return np.concatenate([np.stack([np.full(n, x), along + step / 2 * r], 1) for r, x in enumerate((40.0, 140.0))])


def _planned(plants: np.ndarray, camera_y: np.ndarray, small: int | None = None) -> set[int]:
    """Plant IDs sprayed driving over ``plants``; plant index ``small`` seen at a quarter of the others' area."""
    frames = pass_frames(plants, camera_y, with_motion=True, gsd_m=GSD_M)
    planner = SprayPlanner(SprayConfig(nozzle_row_px=180.0), gsd_mm=GSD_M * 1000, rows=RowConfig())
    out = set()
    for tf in frames:
        if small is not None:
            tf.shape.area[tf.plant_ids == small + 1] *= 0.25
        out |= {e.plant_id for e in planner.update(tf)}
    return out


def test_a_small_plant_on_a_row_between_two_crop_plants_is_not_sprayed():
    # row 0's plants stand 60 px (0.18 m) apart; a weed a quarter of their size stands on the row halfway
    # between its 7th and 8th plant (0.09 m from each): on the row, but undersized at a taken place
    field = _two_rows(60.0, 200.0, 14)
    weed = len(field)
    plants = np.vstack([field, [[42.0, 200.0 + 60.0 * 6.5]]])
    assert weed + 1 not in _planned(plants, np.arange(100) * 12.0, small=weed)
    # the same plant where the sowing puts one (row 0's 8th plant missing, the small one in its place) is
    # a crop plant seen small: sprayed
    gap = np.vstack([np.delete(field, 7, axis=0), [[42.0, 200.0 + 60.0 * 7]]])
    assert len(gap) in _planned(gap, np.arange(100) * 12.0, small=len(gap) - 1)


def test_a_weed_crossing_before_the_first_scheduled_row_fit_is_not_sprayed():
    # the weed between the rows (0.15 m from each) reaches the line in frame 6, before the rows' first
    # scheduled refit (frame 10): the rows, seen 3 times or more since frame 0, are fitted for it there
    field = _two_rows(40.0, -100.0, 28)
    plants = np.vstack([field, [[90.0, 10.0]]])
    frames = pass_frames(plants, np.arange(40) * 12.0, with_motion=True, gsd_m=GSD_M)
    planner = SprayPlanner(SprayConfig(nozzle_row_px=180.0), gsd_mm=GSD_M * 1000, rows=RowConfig())
    events = [e for tf in frames for e in planner.update(tf)]
    crossing = {e.plant_id: e.frame for e in events}
    assert len(plants) not in crossing
    assert any(f < 10 for f in crossing.values())  # crop plants do get sprayed in those first frames


def test_a_small_plant_crossing_before_its_row_has_sprays_is_judged_by_the_crop_plants_in_view():
    # a weed a quarter of the plants' size on row 0 halfway between its 1st and 2nd plant reaches the line
    # before 3 plants of that row are sprayed: the crop plants in view say it is undersized; the others are sprayed
    field = _two_rows(60.0, 200.0, 14)
    plants = np.vstack([field, [[42.0, 230.0]]])
    camera_y = np.arange(100) * 12.0
    assert len(plants) in _planned(plants, camera_y)  # seen at the plants' size: sprayed
    assert _planned(plants, camera_y, small=len(field)) == _planned(field, camera_y)  # the others as without it


def test_with_no_rows_to_find_a_small_plant_is_sprayed_after_the_first_refit():
    # broadcast sowing: plants scattered across the bed, three of them at 0.3 of the others' size, all
    # reaching the line after the rows' first scheduled refit has found none: every plant is crop
    rng = np.random.default_rng(1)
    plants = np.stack([rng.uniform(20, 160, 30), 200.0 + 35.0 * np.arange(30)], 1)
    frames = pass_frames(plants, np.arange(110) * 12.0, with_motion=True, gsd_m=GSD_M)
    planner = SprayPlanner(SprayConfig(nozzle_row_px=180.0), gsd_mm=GSD_M * 1000, rows=RowConfig())
    small = {6, 13, 21}
    sprayed = set()
    for tf in frames:
        tf.shape.area[np.isin(tf.plant_ids, list(small))] *= 0.3
        sprayed |= {e.plant_id for e in planner.update(tf)}
    assert planner.rows is not None and not planner.rows.fit.found
    assert small <= sprayed


def test_a_crop_sized_plant_beside_a_row_plant_off_its_line_is_not_sprayed():
    # row 0's plants stand 60 px (0.18 m) apart on x 40; a weed as big as they are stands 14 px (0.042 m, within
    # the row tolerance) off the line, 15 px along from row 0's 8th plant and before it: at that plant's place
    field = _two_rows(60.0, 200.0, 14)
    weed = np.array([[54.0, 200.0 + 60.0 * 7 - 15.0]])  # the row plant crosses after it: no guard
    camera_y = np.arange(100) * 12.0
    assert _planned(np.vstack([field, weed]), camera_y) == _planned(field, camera_y)
    # the same plant off its line between two row plants (half the spacing from each) is sprayed
    between = np.array([[54.0, 200.0 + 60.0 * 7.5]])
    assert len(field) + 1 in _planned(np.vstack([field, between]), camera_y)


def test_off_line_at_place() -> None:
    along, offset = np.array([0.0, 0.02, 0.3]), np.array([0.001, 0.04, 0.0])
    row, area = np.array([0, 0, 0]), np.array([100.0, 100.0, 100.0])
    assert off_line_at_place(along, offset, row, area, 1, 0.05, 0.4)  # beside plant 0, off the line
    assert not off_line_at_place(along, offset, row, area, 0, 0.05, 0.4)  # the plant on the line
    assert not off_line_at_place(along, offset, row, np.array([30.0, 100.0, 100.0]), 1, 0.05, 0.4)  # 0 too small
    assert not off_line_at_place(along, offset, np.array([0, -1, 0]), area, 1, 0.05, 0.4)  # off every row
    assert not off_line_at_place(along, offset, row, area, 1, 0.01, 0.4)  # farther along than one place
