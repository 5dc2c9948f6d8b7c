"""One plant, one instance, before tracking: join a plant's fragments and split two touching plants.

Both use the field map's prediction of where the stored plants are in this frame (their predicted boxes):

- **fragments** (:func:`group_fragments`): detections lying mostly inside one plant's predicted box (and in
  no other's as much), together spanning no more than that plant's extent, are pieces of it (leaves that a
  vegetation threshold separated, a plant cut by a clod) and become one instance;
- **touching plants** (:func:`split_touching`): a detection covering the predicted centres of two or more
  plants, each with its share of the detection's pixels, is cut between them: each pixel goes to the
  nearest predicted centre, scaled by the plant's predicted size (a weighted Voronoi split).

:func:`regroup` applies both. Pure functions of arrays and :class:`~tracking.instances.Instances`.

A plant first seen in pieces (a seedling whose leaf on a long petiole the threshold cuts off) has no
prediction that covers both: each piece becomes a track. :class:`Riders` remembers, frame by frame, a
smaller track whose sightings stay within the plant's extent of a larger one (``rider_frames`` frames in a
row, both seen complete) and from then on gives the pair one predicted box, their union, so the two pieces
are joined as above and the plant goes on as one instance. A fragment is a leaf: elongated
(``rider_min_ratio``) and a sizeable share of its plant (``rider_min_area_share``); a weed beside a seedling,
mostly small and compact, stays apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracking.instances import Instances


@dataclass(frozen=True)
class FragmentConfig:
    inside: float = 0.7  # a fragment has at least this share of its box inside the plant's predicted box
    max_extent: float = 1.25  # the joined box is at most this times the predicted box, each side
    split_min_share: float = 0.2  # each plant of a split gets at least this share of the detection's pixels
    centre_margin: float = 0.15  # a predicted centre counts as covered this far (share of box size) inside
    rider_frames: int = 5  # a piece beside a larger one this many frames in a row is a fragment of it
    rider_extent_scale: float = 2.5  # beside: centroids within this times the two's joint equivalent radius, ...
    rider_max_m: float = 0.09  # ... and never further than this (in-row neighbours are >= 0.15 m apart)
    rider_max_area_share: float = 0.7  # a fragment is at most this share of its plant's area ...
    rider_min_area_share: float = 0.25  # ... and at least this: a leaf of a seedling, not a small weed beside it
    rider_min_ratio: float = 1.5  # a fragment is a leaf blade, longer than wide (ellipse axis ratio)

    def __post_init__(self) -> None:
        if not (0 < self.inside <= 1 and self.max_extent >= 1 and 0 < self.split_min_share < 0.5):
            raise ValueError("fragments: need 0 < inside <= 1, max_extent >= 1, 0 < split_min_share < 0.5")


def _inside_share(boxes: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """(N, T): the share of each box's area inside each predicted box."""
    iw = (np.minimum(boxes[:, None, 2], pred[None, :, 2]) - np.maximum(boxes[:, None, 0], pred[None, :, 0])).clip(0)
    ih = (np.minimum(boxes[:, None, 3], pred[None, :, 3]) - np.maximum(boxes[:, None, 1], pred[None, :, 1])).clip(0)
    area = ((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])).clip(1e-9)
    return iw * ih / area[:, None]


def group_fragments(boxes: np.ndarray, pred: np.ndarray, cfg: FragmentConfig = FragmentConfig()) -> np.ndarray:
    """Group label (0, 1, ...) per detection box (N, 4): detections sharing a label are one plant.

    Detections inside the same predicted box (``pred`` (T, 4)) by :attr:`FragmentConfig.inside`, more than in
    any other, share a label if their joined box stays within :attr:`FragmentConfig.max_extent` of it.
    """
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    pred = np.asarray(pred, np.float64).reshape(-1, 4)
    n = len(boxes)
    labels = np.arange(n)
    if n < 2 or len(pred) == 0:
        return labels
    share = _inside_share(boxes, pred)
    best = share.argmax(axis=1)
    owned = share[np.arange(n), best] >= cfg.inside
    owner = np.where(owned, best, len(pred))  # len(pred): owned by no plant
    for t in np.flatnonzero(np.bincount(owner, minlength=len(pred) + 1)[:-1] >= 2):  # plants with 2+ pieces
        members = np.flatnonzero(owner == t)
        joined = np.concatenate([boxes[members, :2].min(axis=0), boxes[members, 2:].max(axis=0)])
        pw, ph = pred[t, 2] - pred[t, 0], pred[t, 3] - pred[t, 1]
        if joined[2] - joined[0] <= cfg.max_extent * pw and joined[3] - joined[1] <= cfg.max_extent * ph:
            labels[members] = members[0]
    _, dense = np.unique(labels, return_inverse=True)
    return dense


def merge_groups(instances: Instances, labels: np.ndarray) -> Instances:
    """One instance per label: the union of its members' masks (score: the largest member's)."""
    if len(instances) == 0:
        return instances
    uniq, inv = np.unique(np.asarray(labels), return_inverse=True)
    if uniq.size == len(instances):
        return instances
    order = np.argsort(inv, kind="stable")  # members of each group, in index order
    bounds = np.searchsorted(inv[order], np.arange(uniq.size + 1)).tolist()
    org = instances.origins.tolist()
    areas = instances.areas  # once: a property sums every mask
    masks, origins, big = [], [], []
    for g in range(uniq.size):
        mem = order[bounds[g] : bounds[g + 1]]
        if mem.size == 1:
            one = int(mem[0])
            masks.append(instances.masks[one])
            origins.append(org[one])
            big.append(one)
            continue
        members = mem.tolist()
        x0 = min(org[i][0] for i in members)
        y0 = min(org[i][1] for i in members)
        x1 = max(org[i][0] + instances.masks[i].shape[1] for i in members)
        y1 = max(org[i][1] + instances.masks[i].shape[0] for i in members)
        m = np.zeros((y1 - y0, x1 - x0), bool)
        for i in members:
            ox, oy = org[i][0] - x0, org[i][1] - y0
            h, w = instances.masks[i].shape
            m[oy : oy + h, ox : ox + w] |= instances.masks[i]
        masks.append(m)
        origins.append([x0, y0])
        big.append(int(mem[np.argmax(areas[mem])]))  # score and class: the largest member's
    b = np.asarray(big, np.int64)
    return Instances.from_crops(masks, origins, instances.image_shape, instances.scores[b], instances.classes[b])


def nearest_scaled(x: np.ndarray, y: np.ndarray, ctr: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Index (N,) of the centre (P, 2) nearest to each point (x, y) in units of its ``size`` (P,): the first
    where tied, as ``argmin`` over the (N, P) distances, one contiguous column at a time."""
    owner = np.zeros(x.shape, np.int64)
    best = np.hypot(x - ctr[0, 0], y - ctr[0, 1]) / size[0]
    for k in range(1, len(ctr)):
        q = np.hypot(x - ctr[k, 0], y - ctr[k, 1]) / size[k]
        better = q < best
        owner[better] = k
        np.minimum(best, q, out=best)
    return owner


def split_touching(instances: Instances, pred: np.ndarray, cfg: FragmentConfig = FragmentConfig()) -> Instances:
    """Cut every detection that covers two or more predicted plants' centres (see the module doc)."""
    pred = np.asarray(pred, np.float64).reshape(-1, 4)
    if len(instances) == 0 or len(pred) < 2:
        return instances
    # a plant cut by the image edge is cut where its visible part is: a head entering next to its
    # neighbour has its centre (and size) in view, not beyond the edge where no detection can cover it
    h, w = instances.image_shape
    pred = np.clip(pred, 0.0, [w, h, w, h])
    ctr = np.stack([(pred[:, 0] + pred[:, 2]) / 2, (pred[:, 1] + pred[:, 3]) / 2], axis=1)
    size = np.maximum(np.hypot(pred[:, 2] - pred[:, 0], pred[:, 3] - pred[:, 1]) / 2, 1.0)
    b = instances.boxes.astype(np.float64)
    mx = cfg.centre_margin * (b[:, 2] - b[:, 0])[:, None]
    my = cfg.centre_margin * (b[:, 3] - b[:, 1])[:, None]
    covered = ((ctr[None, :, 0] > b[:, None, 0] + mx) & (ctr[None, :, 0] < b[:, None, 2] - mx)
               & (ctr[None, :, 1] > b[:, None, 1] + my) & (ctr[None, :, 1] < b[:, None, 3] - my))  # fmt: skip
    multi = np.flatnonzero(covered.sum(axis=1) >= 2)
    if not multi.size:
        return instances
    cut: dict[int, list[np.ndarray]] = {}  # detection -> its parts, where it is split
    for i in multi.tolist():
        m = instances.masks[i]
        x0, y0 = (int(v) for v in instances.origins[i])
        plants = np.flatnonzero(covered[i])
        ys, xs = np.nonzero(m)
        owner = nearest_scaled(xs + x0, ys + y0, ctr[plants], size[plants])
        counts = np.bincount(owner, minlength=plants.size)
        big = counts >= cfg.split_min_share * xs.size
        if big.sum() >= 2:
            if not big.all():  # a plant with a sliver of it only: its pixels go to the others, no sliver instance
                plants = plants[big]
                owner = nearest_scaled(xs + x0, ys + y0, ctr[plants], size[plants])
                counts = np.bincount(owner, minlength=plants.size)
            lab = np.zeros(m.shape, np.int32)
            lab[ys, xs] = owner + 1
            cut[i] = [lab == k + 1 for k in range(plants.size) if counts[k]]
    masks: list[np.ndarray] = []
    src: list[int] = []  # the detection each part comes from
    for i, m in enumerate(instances.masks):
        parts = cut.get(i, [m])
        masks.extend(parts)
        src.extend([i] * len(parts))
    idx = np.asarray(src, np.int64)
    return Instances.from_crops(masks, instances.origins[idx], instances.image_shape, instances.scores[idx],
                                instances.classes[idx])  # fmt: skip


def regroup(instances: Instances, pred: np.ndarray, cfg: FragmentConfig = FragmentConfig()) -> Instances:
    """Split touching plants, then join fragments, by the stored plants' predicted boxes ``pred`` (T, 4)."""
    split = split_touching(instances, pred, cfg)
    return merge_groups(split, group_fragments(split.boxes, pred, cfg))


class Riders:
    """Online memory of fragments tracked beside their plant (see the module doc); one per pass."""

    def __init__(self, gsd_mm: float, cfg: FragmentConfig = FragmentConfig()) -> None:
        self.cfg = cfg
        self.max_px = cfg.rider_max_m * 1000.0 / gsd_mm
        self._run: dict[tuple[int, int], int] = {}  # (fragment, plant) -> frames in a row beside it
        self.plant_of: dict[int, int] = {}  # fragment track -> its plant's track

    def observe(
        self, ids: np.ndarray, centroid: np.ndarray, area: np.ndarray, complete: np.ndarray, ratio: np.ndarray
    ) -> None:
        """This frame's tracked sightings: IDs (K,), image centroids (K, 2), areas (K,) px, complete (K,) and
        ellipse axis ratios (K,)."""
        cfg = self.cfg
        ok = np.flatnonzero((np.asarray(ids) > 0) & np.asarray(complete, bool))
        run: dict[tuple[int, int], int] = {}
        if ok.size >= 2:
            c, a, tid = np.asarray(centroid, np.float64)[ok], np.asarray(area, np.float64)[ok], np.asarray(ids)[ok]
            long = np.asarray(ratio, np.float64)[ok] >= cfg.rider_min_ratio
            d = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])
            reach = np.minimum(cfg.rider_extent_scale * np.sqrt((a[:, None] + a[None, :]) / np.pi), self.max_px)
            share = a[:, None] / np.maximum(a[None, :], 1e-9)
            leaf = (share <= cfg.rider_max_area_share) & (share >= cfg.rider_min_area_share) & long[:, None]
            for i, j in zip(*np.nonzero((d <= reach) & leaf), strict=True):
                key = (int(tid[i]), int(tid[j]))
                run[key] = self._run.get(key, 0) + 1
        self._run = run  # a pair not beside each other this frame starts again
        plants = set(self.plant_of.values())
        for (frag, plant), n in sorted(run.items()):
            free = frag not in self.plant_of and frag not in plants and plant not in self.plant_of
            if n >= self.cfg.rider_frames and free:
                self.plant_of[frag] = plant
                plants.add(plant)

    def union(self, ids: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """Predicted boxes with each known fragment's box joined into its plant's (and dropped)."""
        boxes = np.array(boxes, np.float64).reshape(-1, 4)
        if not self.plant_of or len(boxes) < 2:
            return boxes
        at = {int(t): k for k, t in enumerate(np.asarray(ids).tolist())}
        keep = np.ones(len(boxes), bool)
        for frag, f in at.items():  # the fragments in view: never all the pass's (a plant is never a fragment)
            plant = self.plant_of.get(frag)
            p = at.get(plant) if plant is not None else None
            if p is None:
                continue
            boxes[p, :2] = np.minimum(boxes[p, :2], boxes[f, :2])
            boxes[p, 2:] = np.maximum(boxes[p, 2:], boxes[f, 2:])
            keep[f] = False
        return boxes[keep]
