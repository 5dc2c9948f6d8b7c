"""Spray planning, a pipeline stage: one spray per plant ID when its centroid first reaches the nozzle line.

The nozzle line is an image row (``nozzle_row_px``), or — when motion is known (the frame has a camera field
position) — a distance ``nozzle_behind_m`` behind the camera along the pass. A plant is sprayed the first
time its centroid crosses the line, in either direction, between two of its sightings (driving forward it
moves down across the line; driving back, up). A plant first seen already past the line and moving away
never reaches it and is not sprayed, as a real boom behind the camera could not reach it either — except in the
first frame planned, which has no earlier sighting: a plant then straddling the line (its centroid past it by
under ``START_STRADDLE`` of its equivalent radius) is taken to be reaching it and is sprayed there.

The nozzle is the lateral bin of width ``nozzle_width_m``: ``nozzle_count`` bins side by side, centred on the
image centre, numbered from the image's left. The dose is ``ml_per_cm2`` times the plant's canopy area (its
latest complete sighting, else the current one).

Only crop plants are sprayed: with ``rows`` (a :class:`~tracking.rows.RowConfig`) and a known ground sampling, the
crop rows are refitted every few frames from the plants seen so far (the 2,000 seen last;
:class:`~tracking.online_rows.OnlineRows`; before the first scheduled refit, also in each frame where a plant
crosses the line, so the drive's first sprays do not go out before any row could be found) and a plant off every
row is not sprayed; until rows are found, every plant counts as on a row. A plant on a row is not crop either
where it is undersized and at a taken place, as the offline labels have it (:mod:`tracking.rowplants`): smaller
than ``rows.min_area_share`` of the median plant sprayed lately on its row (3 at least), and within
``1 - rows.same_place_share`` of the row's spacing (the median gap between its sprayed plants) of one of them along the
row (an in-row weed or a fragment beside a sprayed plant; a small plant where the sowing puts one is sprayed);
where that cannot tell (fewer than 3 plants sprayed lately on its row, or it lies off every row where it is now;
while no rows are found, until the first scheduled refit), where it is smaller than that share of the median
complete crop plant in view (3 at least: a weed among the first plants of a pass; a crop plant that small there,
with no sprayed neighbours to tell its place by, is not sprayed either). A plant is on a row by its mean position
so far, or — where that is off every row — by where its complete sightings have been lately (a moving average,
weight ``RECENT_WEIGHT``), if it is crop-sized (``rows.min_area_share`` of the median plant sprayed lately, so a
leaf cut off its plant and tracked beside it is not): a track may begin on a weed or on a cap at the image edge
(whose position is a guess) before the plant enters whole, and that start must not make the plant a weed.
Nor is a plant crop that shares its place along its row (closer than ``rows.same_place_share`` of the spacing)
with a complete crop plant in view at least ``rows.min_area_share`` of its size and nearer the row's line
(:func:`~tracking.rowplants.off_line_at_place`): a crop-sized weed beside a crop plant; it is held for good.

A plant ID is sprayed at most once, so a re-identified plant is never sprayed again. A plant whose ID
changed, or a fragment of a plant tracked beside it, would be: with ``guard`` (the default) a crossing
within a plant radius of a plant already sprayed in this pass (or earlier in this frame; the largest
crossing plant goes first) does not fire and is logged in :attr:`SprayPlanner.suppressed` (summary.json
``outputs.sprays_suppressed`` and ``suppressed_sprays``); so, before it, does a crossing plant undersized
(``rows.min_area_share``) against a crop plant in view within a plant radius of it that is not sprayed yet (a
weed split off that plant crossing first: that plant's spray covers it). The radius is ``guard_scale``
times the equivalent radius (√(area/π)) of the two together (a seedling split in two: its halves' centroids
lie ~2 equivalent radii apart), between ``double_radius_m`` and ``guard_max_m``. A spray that still
fires within ``double_radius_m`` of an earlier one (guard off) is flagged ``suspected_double``. Ground
positions are the field positions when motion is known; otherwise they are dead-reckoned from the tracked
plants themselves (median image shift of plants tracked from one frame to the next), in pixels.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from replay.geometry import SprayConfig, px_to_cm2
from replay.records import TrackedFrame
from replay.stages.deadreckon import DeadReckoning
from replay.stages.spray_events import SprayEvent, Suppressed
from tracking.online_rows import OnlineRows
from tracking.rowplants import off_line_at_place, small_at_taken_place, spacing, undersized
from tracking.rows import OFF_ROW, RowConfig, label_rows

__all__ = ["SprayConfig", "SprayEvent", "SprayPlanner", "SprayStage", "Suppressed", "nozzle_index"]

RECENT_WEIGHT = 0.25  # weight of the newest complete sighting in a plant's recent position (about its last 4-8)
START_STRADDLE = 0.5  # in the first frame, a plant this share of its equivalent radius past the line straddles it
RECENT_SPRAYS = 200  # the crop's size: the median area of the plants sprayed last


def nozzle_index(x_from_centre_px: np.ndarray, width_px: float, count: int) -> np.ndarray:
    """Nozzle index (0 at the image's left) of lateral image offsets from the image centre (px): ``count``
    bins of ``width_px`` side by side, centred on the image centre; offsets beyond the boom clip to the end."""
    k = np.floor(np.asarray(x_from_centre_px, np.float64) / width_px + count / 2)
    return np.clip(k, 0, count - 1).astype(np.int64)


def _undersized_against(area_px: float, others_px: np.ndarray, cfg: RowConfig) -> bool:
    """Under ``cfg.min_area_share`` of the median of ``others_px`` (:func:`~tracking.rowplants.undersized`)."""
    area = np.concatenate([[area_px], np.asarray(others_px, np.float64)])
    return bool(undersized(area, np.arange(area.size) > 0, cfg.min_area_share)[0])


class SprayPlanner:
    """Decides, frame by frame, which plants get sprayed. Pure logic: :class:`SprayStage` runs it in the
    pipeline and puts each frame's sprays on the frame (``TrackedFrame.sprays``) for the sinks."""

    def __init__(
        self, cfg: SprayConfig | None = None, gsd_mm: float | None = None, rows: RowConfig | None = None
    ) -> None:
        cfg = (cfg or SprayConfig()).resolved()
        self.rows = OnlineRows(rows) if rows is not None and gsd_mm is not None else None  # skip off-row plants
        self.cfg = cfg
        self.gsd_mm = gsd_mm
        self.gsd_m = None if gsd_mm is None else gsd_mm / 1000.0
        self.sprayed: set[int] = set()  # every plant ID sprayed (the events go to the frames, not kept here)
        self.suppressed: list[Suppressed] = []
        self._held: set[int] = set()  # IDs whose crossing was suppressed: never sprayed later either
        # every spray's ground position, area and plant ID (the guard and double test look back over the whole
        # pass): arrays grown by doubling, the first ``sprays`` rows used
        self.sprays = 0
        self._ground = np.zeros((0, 2))
        self._area = np.zeros(0)
        self._pid = np.zeros(0, np.int64)
        self._last_complete_area: dict[int, float] = {}
        self._past_line: dict[int, bool] = {}  # each plant's side of the line at its latest sighting
        self._start: int | None = None  # the first frame planned
        self._recent: dict[int, np.ndarray] = {}  # each plant's recent position (complete sightings; with rows)
        self._dr = DeadReckoning()
        # the latest sprays' ground positions (metres, with a GSD) and areas, for the in-row size test
        self._recent_sprays: deque[tuple[np.ndarray, float]] = deque(maxlen=RECENT_SPRAYS)
        self.row_px: float | None = cfg.nozzle_row_px
        self.behind_m: float | None = cfg.nozzle_behind_m
        self.image_shape: tuple[int, int] | None = None

    def _resolve(self, shape: tuple[int, int]) -> None:
        h, w = shape
        self.image_shape = shape
        if self.row_px is None:
            self.row_px = h * 5.0 / 6.0
        if self.behind_m is None and self.gsd_m is not None:
            self.behind_m = (self.row_px - (h - 1) / 2.0) * self.gsd_m  # pixel-centre coordinates

    @property
    def nozzle_width_px(self) -> float:
        width_m = self.cfg.nozzle_width_m
        return width_m / self.gsd_m if self.gsd_m and width_m else self.cfg.nozzle_width_px

    def resolved(self) -> dict[str, Any]:
        """The nozzle geometry actually used (for summary.json; :func:`nozzle_index` reads it back)."""
        return {
            "nozzle_row_px": self.row_px,
            "nozzle_behind_m": self.behind_m,
            "gsd_mm": None if self.gsd_m is None else self.gsd_m * 1000,
            "nozzle_width_px": self.nozzle_width_px,
            "nozzle_count": self.cfg.nozzle_count,
        }

    def nozzle_of(self, x_from_centre_px: np.ndarray) -> np.ndarray:
        """Nozzle index of lateral image offsets from the image centre (px)."""
        return nozzle_index(x_from_centre_px, self.nozzle_width_px, int(self.cfg.nozzle_count or 1))

    def update(self, tf: TrackedFrame) -> list[SprayEvent]:
        """The sprays triggered in this frame."""
        inst, shape = tf.instances, tf.shape
        if self._start is None:
            self._start = tf.frame.index
        if self.image_shape is None:
            self._resolve(inst.image_shape)
        h, w = inst.image_shape
        ids = tf.plant_ids.astype(np.int64)
        cxy = shape.centroid.astype(np.float64)
        self._dr.update(ids, tf.kinds, cxy)
        for k in np.flatnonzero(shape.complete):
            self._last_complete_area[int(ids[k])] = float(shape.area[k])
        if len(ids) == 0:
            return []
        cam, fxy, behind, gsd_m, row = tf.camera_xy, tf.field_xy, self.behind_m, self.gsd_m, self.row_px
        assert row is not None  # set by _resolve
        use_field = cam is not None and fxy is not None and behind is not None and gsd_m is not None
        if cam is not None and fxy is not None and behind is not None and gsd_m is not None:
            over = ((cam[0] - fxy[:, 0]) - behind) / gsd_m  # pixels past the line
            past = (cam[0] - fxy[:, 0]) >= behind
            x_rel = (fxy[:, 1] - cam[1]) / gsd_m
            ground = fxy
        else:
            fxy = np.full((len(ids), 2), np.nan)
            over = cxy[:, 1] - row
            past = cxy[:, 1] >= row
            x_rel = cxy[:, 0] - (w - 1) / 2.0
            ground = self._dr.ground(cxy, ((w - 1) / 2.0, (h - 1) / 2.0))
        before = [self._past_line.get(int(p)) for p in ids]
        if tf.frame.index == self._start:  # no earlier sighting: a plant straddling the line is reaching it
            straddle = past & (over < START_STRADDLE * np.sqrt(np.maximum(shape.area, 0.0) / np.pi))
            before = [False if straddle[i] else b for i, b in enumerate(before)]
        self._past_line.update(zip(ids.tolist(), past.tolist(), strict=True))
        crossed = [i for i in range(len(ids)) if before[i] is not None and before[i] != bool(past[i])]
        nozzles = self.nozzle_of(x_rel)
        crop = np.ones(len(ids), bool)
        ground_m = ground if use_field or gsd_m is None else ground * gsd_m  # metres (field, or dead-reckoned px)
        if self.rows is not None and gsd_m is not None:
            half = (w - 1) / 2.0  # what the camera saw of each plant: at the lateral edge, where, how big
            edge = (inst.boxes[:, 0] <= 1) | (inst.boxes[:, 2] >= w - 1)
            area = np.where(shape.complete, shape.area, np.nan)
            self.rows.update(ids, ground_m, edge, (cxy[:, 0] - half) / half, area)
            if crossed and self.rows.frames < self.rows.refit_every:  # no scheduled fit yet: fit now
                self.rows.refit()
            self._update_recent(ids, ground_m, shape.complete)
            crop = self.rows.is_crop(ids, ground_m)
            late = [i for i in crossed if not crop[i] and int(ids[i]) in self._recent]
            late = [i for i in late if self._crop_sized(self._last_complete_area.get(int(ids[i]), shape.area[i]))]
            if late:  # off the rows by its mean so far: on them by where it has been lately?
                where = np.array([self._recent[int(ids[i])] for i in late])
                crop[late] = label_rows(self.rows.fit, where[:, 0], where[:, 1], self.rows.cfg).crop
        radius = self._radius(use_field)
        areas = {i: self._last_complete_area.get(int(ids[i]), float(shape.area[i])) for i in crossed}
        if self.rows is not None:
            view = np.asarray(shape.complete, bool) & crop
            found = self.rows.fit.found
            start = found or self.rows.frames < self.rows.refit_every  # no rows after the first refit: none
            for i in crossed:
                pid = int(ids[i])
                if pid <= 0 or pid in self.sprayed or pid in self._held or not crop[i]:
                    continue
                small = self._in_row_small(ground_m[i], areas[i]) if found else None
                if small is None and start:  # its row cannot tell: the crop plants in view do
                    small = self._small_in_view(areas[i], shape.area[view & (np.arange(len(ids)) != i)])
                crop[i] = not small
            if found and crossed:  # of two plants at one place of a row, the one off the line is a weed
                last = self._last_complete_area
                size = np.array([last.get(int(p), float(a)) for p, a in zip(ids, shape.area, strict=True)])
                others = np.asarray(shape.complete, bool) & crop & ~np.isin(ids, list(self._held))
                for i in [i for i in crossed if crop[i] and self._off_line(i, ground_m, others, size)]:
                    crop[i] = False
                    self._held.add(int(ids[i]))
        beside = self._beside_bigger(ids, ground, crop, crossed, shape.area, use_field) if crossed else set()
        out = []
        for i in sorted(crossed, key=lambda k: -areas[k]):  # the largest first: a fragment beside it is held
            pid = int(ids[i])
            if pid in self.sprayed or pid in self._held or pid <= 0 or not crop[i]:
                continue
            if i in beside:
                self._held.add(pid)
                continue
            area_px = areas[i]
            cm2 = px_to_cm2(self.gsd_mm)
            area_cm2 = None if cm2 is None else area_px * cm2
            double_of = None
            if self.sprays:
                d = np.hypot(*(self._ground[: self.sprays] - ground[i]).T)
                j = int(np.argmin(d))
                near = int(self._pid[j])
                guard = self._guard_radius(area_px, float(self._area[j]), use_field)
                if self.cfg.guard and d[j] < guard:
                    self._held.add(pid)
                    self.suppressed.append(Suppressed(tf.frame.index, pid, near, float(d[j]), guard))
                    continue
                if d[j] < radius:
                    double_of = near
            ev = SprayEvent(
                frame=tf.frame.index,
                t_ns=tf.frame.t_ns,
                plant_id=pid,
                nozzle=int(nozzles[i]),
                dose_ml=None if area_cm2 is None else area_cm2 * float(self.cfg.ml_per_cm2 or 0.0),
                area_cm2=area_cm2,
                area_px=area_px,
                x_px=float(cxy[i, 0]),
                y_px=float(cxy[i, 1]),
                along_m=float(fxy[i, 0]) if use_field else None,
                across_m=float(fxy[i, 1]) if use_field else None,
                ground_x=float(ground[i, 0]),
                ground_y=float(ground[i, 1]),
                suspected_double=double_of is not None,
                double_of=double_of,
                line="field" if use_field else "image",
            )
            self.sprayed.add(pid)
            self._remember(ground[i], area_px, pid)
            self._recent_sprays.append((ground_m[i].copy(), float(ev.area_px)))
            out.append(ev)
        return out

    def _remember(self, ground: np.ndarray, area_px: float, pid: int) -> None:
        n = self.sprays
        if n == len(self._pid):  # full: double
            grow = max(n, 64)
            self._ground = np.concatenate([self._ground, np.zeros((grow, 2))])
            self._area = np.concatenate([self._area, np.zeros(grow)])
            self._pid = np.concatenate([self._pid, np.zeros(grow, np.int64)])
        self._ground[n], self._area[n], self._pid[n] = ground, area_px, pid
        self.sprays = n + 1

    def _beside_bigger(self, ids: np.ndarray, ground: np.ndarray, crop: np.ndarray, crossed: list[int],
                       area_now: np.ndarray, use_field: bool) -> set[int]:  # fmt: skip
        """The crossing plants (indices) undersized (``rows.min_area_share``) against a crop plant in view, not
        sprayed yet, within a plant radius of it: that plant's spray covers them (a weed or a leaf split off
        it, crossing first; the guard holds them after that spray anyway)."""
        if self.rows is None or not self.cfg.guard:
            return set()
        area = [self._last_complete_area.get(int(p), float(a)) for p, a in zip(ids, area_now, strict=True)]
        free = [j for j, p in enumerate(ids.tolist()) if crop[j] and p > 0 and p not in self.sprayed
                and p not in self._held]  # fmt: skip
        share = self.rows.cfg.min_area_share
        out: set[int] = set()
        for i in crossed:
            for j in free:
                near = float(np.hypot(*(ground[i] - ground[j]))) < self._guard_radius(area[i], area[j], use_field)
                if j != i and area[i] < share * area[j] and near:
                    out.add(i)
                    break
        return out

    def _crop_sized(self, area_px: float) -> bool:
        """At least ``rows.min_area_share`` of the median plant sprayed lately (a leaf cut off a plant is not)."""
        if self.rows is None or self.sprays < 3:
            return True
        return not _undersized_against(area_px, np.array([a for _, a in self._recent_sprays]), self.rows.cfg)

    def _in_row_small(self, xy_m: np.ndarray, area_px: float) -> bool | None:
        """On a row, undersized against the plants sprayed lately on it, and at the place of one of them
        (:func:`~tracking.rowplants.small_at_taken_place`, as the offline pass labels plants); None where
        it lies off every row where it is now or fewer than 3 plants were sprayed lately on its row."""
        assert self.rows is not None
        cfg, fit = self.rows.cfg, self.rows.fit
        sprayed = np.array([p for p, _ in self._recent_sprays]).reshape(-1, 2)
        both = np.vstack([xy_m[None], sprayed])
        rows = label_rows(fit, both[:, 0], both[:, 1], cfg).row
        on = rows == rows[0]  # the plant itself and those sprayed lately on its row
        if rows[0] == OFF_ROW or on.sum() < 4:  # off every row where it is now, or too few sprays on its row
            return None
        area = np.array([area_px, *(a for _, a in self._recent_sprays)])[on]
        taken = np.arange(area.size) > 0  # the sprayed plants' places
        small = small_at_taken_place(area, both[on, 0], np.zeros(area.size, np.int64), taken, cfg.min_area_share,
                                     cfg.same_place_share, cfg.place_m, taken)  # fmt: skip
        return bool(small[0])

    def _off_line(self, i: int, xy_m: np.ndarray, others: np.ndarray, area: np.ndarray) -> bool:
        """Plant ``i`` at one place of its row with a plant in view (``others``) as big (``rows.min_area_share``)
        nearer the row's line (:func:`~tracking.rowplants.off_line_at_place`): one place is closer along the
        row than ``rows.same_place_share`` of the median gap between its plants sprayed lately (3 at least)."""
        assert self.rows is not None
        cfg, fit = self.rows.cfg, self.rows.fit
        idx = np.flatnonzero(others | (np.arange(others.size) == i))
        lab = label_rows(fit, xy_m[idx, 0], xy_m[idx, 1], cfg)
        me = int(np.searchsorted(idx, i))
        sprayed = np.array([p for p, _ in self._recent_sprays]).reshape(-1, 2)
        along = np.sort(sprayed[label_rows(fit, sprayed[:, 0], sprayed[:, 1], cfg).row == lab.row[me], 0])
        gap = spacing(along, cfg.place_m)
        if lab.row[me] == OFF_ROW or gap is None:
            return False
        place = cfg.same_place_share * gap
        return off_line_at_place(xy_m[idx, 0], lab.row_offset_m, lab.row, area[idx], me, place, cfg.min_area_share)

    def _small_in_view(self, area_px: float, view_px: np.ndarray) -> bool:
        """Under ``rows.min_area_share`` of the median complete crop plant in view (at least 3 of them): at
        the start of a pass, before its row has sprays to compare with, a weed among crop plants."""
        assert self.rows is not None
        if view_px.size < 3:
            return False
        return _undersized_against(area_px, view_px, self.rows.cfg)

    def _update_recent(self, ids: np.ndarray, xy: np.ndarray, complete: np.ndarray) -> None:
        for i in np.flatnonzero(np.asarray(complete, bool) & np.isfinite(xy).all(axis=1)):
            pid = int(ids[i])
            old = self._recent.get(pid)
            self._recent[pid] = xy[i].copy() if old is None else old + RECENT_WEIGHT * (xy[i] - old)

    def _radius(self, use_field: bool) -> float:
        if use_field:
            return self.cfg.double_radius_m
        return self.cfg.double_radius_m / self.gsd_m if self.gsd_m else self.cfg.double_radius_px

    def _guard_radius(self, area_a_px: float, area_b_px: float, use_field: bool) -> float:
        """A plant radius around a sprayed plant, in ground units (metres with field positions, else pixels)."""
        lo = self._radius(use_field)
        hi = lo * self.cfg.guard_max_m / self.cfg.double_radius_m if self.cfg.double_radius_m > 0 else lo
        own = self.cfg.guard_scale * float(np.sqrt(max(area_a_px + area_b_px, 0.0) / np.pi))  # pixels
        if use_field and self.gsd_m:
            own *= self.gsd_m
        return float(np.clip(own, lo, max(lo, hi)))


class SprayStage:
    """The pipeline stage: plans each frame's sprays and puts them on it (``tf.sprays``)."""

    name = "spray"

    def __init__(
        self, cfg: SprayConfig | None = None, gsd_mm: float | None = None, rows: RowConfig | None = None
    ) -> None:
        self.planner = SprayPlanner(cfg, gsd_mm, rows)

    def __call__(self, tf: TrackedFrame) -> None:
        tf.sprays = tuple(self.planner.update(tf))

    def summary(self) -> dict[str, Any]:
        held = self.planner.suppressed
        return {"spray_geometry": self.planner.resolved(), "sprays_suppressed": len(held),
                "suppressed_sprays": [h.row() for h in held]}  # fmt: skip
