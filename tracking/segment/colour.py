"""Split a weed off the crop plant it touches by its colour: a part of a detection of another chromaticity.

An excess-green threshold sees a weed under or against a crop plant's leaves as one blob, and a weed
inside the plant's outline is no lobe (:mod:`tracking.segment.lobes`). Many weeds differ from the crop in
hue, though (a lettuce is a pale yellow-green, many broadleaf weeds a deeper or bluer green), and colour
needs no shape. :func:`split_colours`, per detection of at least ``min_body_px`` pixels:

1. the chromaticity (r, g, b) = (R, G, B) / (R + G + B) of its lit pixels (R + G + B >= ``dark_floor``),
   averaged over a ``smooth_px`` box of such pixels (leaf texture, veins). Chromaticity, not brightness:
   a plant's shaded side and the shadows cast on it keep their hue and do not split it;
2. the detection's own colour: the mean and covariance of its chromaticity, refitted on the pixels inside
   its 97.5 % ellipse (a weed of another colour falls outside and does not pull it). The model is each
   detection's own, so it adapts to the field, the light and the camera, and a small weed in a large plant
   is found as well as a large one;
3. odd pixels lie more than ``min_sep`` standard deviations (Mahalanobis) off that colour; opened by
   ``open_px`` (leaf rims mixed with the soil, veins) and joined within ``join_px`` (a crop leaf lying across
   the weed), they form the candidate parts;
4. a part is a weed piece of its own where its mean colour lies ``min_delta`` or more off the plant's (where
   crop and weed look alike, as a volunteer of the crop does, nothing happens), it has at least
   ``min_area_px`` pixels and ``min_area_share`` of the detection (a smaller part, seen in some frames and
   not in others, would flicker between a track of its own and its plant's) and at most ``max_share``, and it
   does not hold the plant's centroid (a lettuce's paler heart lies there); its outline: the pixels next to it
   whose colour is nearer its own than the plant's.

Steps 1-2 run for all detections of a frame at once, on a sample of every other pixel each way of a grid of
every ``step``-th pixel; steps 3-4 on that grid, only for the few detections with enough odd pixels. A
detection cut by the image edge is left whole, as by the lobes: a plant entering the view is matched to its
stored track by position, and its weed's piece, split off there, would compete with it. Crop or weed is then
the crop rows' call, as for the lobes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracking.instances import Instances

_INLIER = 7.38  # squared Mahalanobis distance: chi-square, 2 degrees of freedom, 97.5 %
_MAX_PX = 256  # the largest box or disc a setting may ask for (a leaf's scale, not the frame's)


@dataclass(frozen=True)
class ColourConfig:
    """When part of a detection is a weed of another colour (pixel sizes in full-resolution pixels)."""

    enabled: bool = True
    min_body_px: int = 4000  # only detections this large are tested (a crop plant with a weed against it)
    min_area_px: int = 100  # a weed piece has this many pixels at least (≈ 2 cm² at 1.4 mm/px) ...
    min_area_share: float = 0.015  # ... and this share of its detection (smaller: leaf colour noise, flicker)
    max_share: float = 0.45  # ... and at most this share of the detection (the crop keeps the larger part)
    min_sep: float = 4.0  # a pixel this many standard deviations off its detection's own colour is odd ...
    min_delta: float = 0.045  # ... and a weed piece's mean this far off the plant's (Euclidean, r + g + b = 1)
    dark_floor: int = 150  # pixels dimmer than this R + G + B have no reliable chromaticity
    smooth_px: int = 6  # chromaticity averaged over this box of lit detection pixels
    open_px: int = 6  # the odd pixels' mask opened by this disc
    join_px: int = 16  # parts of it closer than this are one weed (a crop leaf lying across it)
    step: int = 2  # measured on every step-th pixel each way

    def __post_init__(self) -> None:
        if self.min_body_px < 0 or self.min_area_px < 1 or not 0 <= self.min_area_share < self.max_share < 1:
            raise ValueError("colour: need min_body_px >= 0, min_area_px >= 1, 0 <= min_area_share < max_share < 1")
        if not (self.min_sep > 0 and self.min_delta >= 0 and self.step >= 1):  # NaN fails too
            raise ValueError("colour: need min_sep > 0, min_delta >= 0, step >= 1")
        if self.dark_floor < 0 or not all(0 <= v <= _MAX_PX for v in (self.smooth_px, self.open_px, self.join_px)):
            raise ValueError(f"colour: need dark_floor >= 0 and smooth_px, open_px, join_px in [0, {_MAX_PX}]")


class _Frame:
    """The window of the tested detections on the sub-grid, the j-th of them painted in as label j + 1, with
    the summed colours over the smoothing box (``f``, ``s``); ``xb``, ``xr``/``of``: a sample of the detections' lit
    pixels (every other one of the grid each way), their chromaticity b, r and detection."""

    def __init__(self, image: np.ndarray, inst: Instances, which: np.ndarray, cfg: ColourConfig) -> None:
        st = cfg.step
        self.st = st
        box = inst.boxes[which]  # the window of the tested detections, on the sub-grid
        self.wx, self.wy = int(box[:, 0].min()) // st, int(box[:, 1].min()) // st
        x1, y1 = -(-int(np.ceil(box[:, 2].max())) // st), -(-int(np.ceil(box[:, 3].max())) // st)
        win = image[self.wy * st : y1 * st, self.wx * st : x1 * st]
        hs, ws = -(-win.shape[0] // st), -(-win.shape[1] // st)
        img = cv2.resize(win, (ws, hs), interpolation=cv2.INTER_AREA) if st > 1 else np.ascontiguousarray(win)
        self.lab = np.zeros((hs, ws), np.int32)
        self.cut: dict[int, tuple[int, int, np.ndarray]] = {}  # j -> its mask on the sub-grid and where
        for j, k in enumerate(which):
            m = inst.masks[k]
            x0, y0 = (int(v) for v in inst.origins[k])
            oy, ox = -y0 % st, -x0 % st  # the first full-resolution row / column on the sub-grid
            sub = m[oy::st, ox::st]
            sy, sx = (y0 + oy) // st - self.wy, (x0 + ox) // st - self.wx
            view = self.lab[sy : sy + sub.shape[0], sx : sx + sub.shape[1]]
            view[sub] = j + 1
            self.cut[j] = (sx, sy, sub)
        b, g, r = cv2.split(img)
        total = cv2.add(cv2.add(b, g, dtype=cv2.CV_32F), r, dtype=cv2.CV_32F)
        self.bright = total >= cfg.dark_floor
        valid = (self.lab > 0) & self.bright
        lit = cv2.bitwise_and(img, img, mask=valid.view(np.uint8))
        k = max(1, round(cfg.smooth_px / st))
        f = cv2.boxFilter(lit, cv2.CV_32F, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)
        self.f = f
        self.s = cv2.transform(f, np.ones((1, 3), np.float32)).reshape(hs, ws)
        sample = np.zeros((hs, ws), bool)
        sample[::2, ::2] = valid[::2, ::2]
        at = np.flatnonzero(sample.ravel() & (self.s.ravel() > 0))
        self.xb, self.xr = self.chroma(at)
        self.of = self.lab.ravel()[at].astype(np.intp) - 1  # intp: bincount and gathers need no cast

    def chroma(self, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The float64 chromaticity b and r of the flat sub-grid pixels ``at`` (g = 1 - b - r is not needed)."""
        s = np.maximum(self.s.ravel()[at].astype(np.float64), 1e-6)
        f = self.f.reshape(-1, 3)
        return f[at, 0] / s, f[at, 2] / s


def _fit(xb: np.ndarray, xr: np.ndarray, of: np.ndarray, w: np.ndarray | None, n: int) -> tuple[np.ndarray, ...]:
    """Per detection, the means of b and r and the inverse covariance's (0, 0), (0, 1), (1, 1) entries of the
    chromaticity samples ``xb``, ``xr`` of detections ``of`` with 0/1 weights ``w`` (None: all 1), and each
    sample's squared Mahalanobis distance from its detection's colour. The sums are those of ``np.bincount``
    over all samples in order: a weight of 0 adds 0 to them, one of 1 the sample's own term."""
    if w is None:
        cnt: np.ndarray = np.bincount(of, minlength=n).astype(np.float64)
        sb, sr = xb, xr
    else:
        cnt, sb, sr = np.bincount(of, w, n), w * xb, w * xr
    safe = np.maximum(cnt, 1e-9)
    mb, mr = np.bincount(of, sb, n) / safe, np.bincount(of, sr, n) / safe
    db, dr = xb - mb[of], xr - mr[of]
    bb, br, rr = db * db, db * dr, dr * dr
    wbb, wbr, wrr = (bb, br, rr) if w is None else (w * bb, w * br, w * rr)
    sxx = np.bincount(of, wbb, n) / safe + 1e-8  # a flat colour: noise of 1e-4 in chromaticity
    syy = np.bincount(of, wrr, n) / safe + 1e-8
    sxy = np.bincount(of, wbr, n) / safe
    det = sxx * syy - sxy**2
    i00, i01, i11 = syy / det, -sxy / det, sxx / det
    return mb, mr, i00, i01, i11, bb * i00[of] + 2.0 * br * i01[of] + rr * i11[of]


def _d2(db: np.ndarray, dr: np.ndarray, i00: np.ndarray | float, i01: np.ndarray | float,
        i11: np.ndarray | float) -> np.ndarray:  # fmt: skip
    """Squared Mahalanobis distances of the offsets (db, dr) under the inverse covariance (i00, i01, i11)."""
    return db * db * i00 + 2.0 * db * dr * i01 + dr * dr * i11


def _delta(db: np.ndarray, dr: np.ndarray) -> np.ndarray:
    """Euclidean chromaticity distance from differences in b and r (g = 1 - b - r)."""
    return np.sqrt(db**2 + dr**2 + (db + dr) ** 2)


@dataclass(frozen=True)
class _Model:
    """Per tested detection its own colour: the robust mean (b, r) and inverse covariance (i00, i01, i11) of its
    chromaticity, and whether it holds enough pixels of another colour to look closer."""

    mean: np.ndarray  # (n, 2)
    inv: np.ndarray  # (n, 3)
    odd: np.ndarray

    def d2(self, k: int, xb: np.ndarray, xr: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distances of chromaticities (``xb``, ``xr``) from detection ``k``'s colour."""
        i00, i01, i11 = (float(v) for v in self.inv[k])
        return _d2(xb - self.mean[k, 0], xr - self.mean[k, 1], i00, i01, i11)


def _models(fr: _Frame, n_det: int, cfg: ColourConfig) -> _Model:
    """Each detection's colour (see the module doc, steps 1-3), from the frame's pixel sample: mean and
    covariance, refitted twice on the pixels within the 97.5 % ellipse (a weed of another colour leaves it)."""
    xb, xr, of = fr.xb, fr.xr, fr.of
    w = None
    for _ in range(3):
        mb, mr, i00, i01, i11, d2 = _fit(xb, xr, of, w, n_det)
        w = (d2 < _INLIER).astype(np.float64)
    odd = np.flatnonzero(d2 > cfg.min_sep**2)  # few: their counts and means on them alone
    n_odd = np.bincount(of[odd], minlength=n_det).astype(np.float64)
    safe = np.maximum(n_odd, 1e-9)
    ob, orr = np.bincount(of[odd], xb[odd], n_det) / safe, np.bincount(of[odd], xr[odd], n_det) / safe
    delta = _delta(ob - mb, orr - mr)
    min_px = cfg.min_area_px / (4 * cfg.step * cfg.step)  # the sample: every other grid pixel each way
    return _Model(
        np.stack([mb, mr], 1), np.stack([i00, i01, i11], 1), (n_odd >= min_px) & (delta >= 0.5 * cfg.min_delta)
    )


def _pieces(fr: _Frame, k: int, model: _Model, cfg: ColourConfig) -> np.ndarray | None:
    """Sub-grid label image (0 the plant) of detection ``k``'s weed pieces (see the module doc), or None."""
    sx, sy, sub = fr.cut[k]
    h, w = sub.shape
    inside = (fr.lab[sy : sy + h, sx : sx + w] == k + 1) & sub
    lit = inside & fr.bright[sy : sy + h, sx : sx + w] & (fr.s[sy : sy + h, sx : sx + w] > 0)
    at_px = np.flatnonzero(lit)  # flat in the box: flat indexing, not (ys, xs)
    ys, xs = np.divmod(at_px, w)
    xb, xr = fr.chroma((ys + sy) * fr.lab.shape[1] + xs + sx)
    mk = model.d2(k, xb, xr) > cfg.min_sep**2
    if mk.all() or not mk.any():
        return None
    odd = np.zeros((h, w), np.uint8)
    odd.ravel()[at_px[mk]] = 1
    d = max(1, round(cfg.open_px / cfg.step))
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d)) if d >= 2 else None
    opened = cv2.morphologyEx(odd, cv2.MORPH_OPEN, ker) if ker is not None else odd
    # parts a crop leaf lying across a weed cut apart are one weed: join parts within ``join_px``
    dj = max(1, round(cfg.join_px / cfg.step))
    joined = cv2.morphologyEx(opened, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (dj, dj)))
    m, cc = cv2.connectedComponents(joined, connectivity=8, ltype=cv2.CV_32S)
    if m <= 1:
        return None
    cc = np.where(opened > 0, cc, 0).astype(np.int32)  # the parts' own pixels
    at = cc.ravel()[at_px]
    area = np.bincount(at, minlength=m)[:m].astype(np.float64)
    safe = np.maximum(area, 1.0)
    db = np.bincount(at, xb, m)[:m] / safe - model.mean[k, 0]
    dr = np.bincount(at, xr, m)[:m] / safe - model.mean[k, 1]
    size = float(inside.sum())
    keep = (area >= max(cfg.min_area_px / (cfg.step * cfg.step), cfg.min_area_share * size)) & (
        area <= cfg.max_share * size
    )
    keep &= _delta(db, dr) >= cfg.min_delta  # each part of a colour of its own, not the plant's rim or veins
    keep[0] = False
    # the crop's centroid: a part holding it is the plant's own (a paler heart), not a weed beside it
    n_in = len(ys) - int(np.count_nonzero(mk))  # its mean position: exact integer sums, less the few odd ones
    cy, cx = (float(int(v.sum()) - int(v[mk].sum())) / n_in for v in (ys, xs))
    keep[cc[int(round(cy)), int(round(cx))]] = False
    if not keep.any():
        return None
    dense = np.zeros(m, np.int32)
    dense[keep] = np.arange(1, int(keep.sum()) + 1)
    lab = dense[cc]
    # its outline: the pixels near a piece whose colour is nearer the piece's than the plant's (unlit ones too)
    g = max(3, round((cfg.open_px + cfg.smooth_px) / cfg.step))
    grown = cv2.dilate(lab.astype(np.uint16), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (g, g))).astype(np.int32)
    near = (lab == 0) & (grown > 0) & inside
    own = np.zeros((int(keep.sum()) + 1, 2))
    own[1:] = np.stack([db[keep], dr[keep]], 1)  # the pieces' colours, off the plant's
    ring = np.flatnonzero(near.ravel()[at_px])  # the lit pixels near a piece: only they can join it
    at_g = grown.ravel()[at_px[ring]]
    eb, er = xb[ring] - model.mean[k, 0], xr[ring] - model.mean[k, 1]
    sel = _delta(eb - own[at_g, 0], er - own[at_g, 1]) < _delta(eb, er)
    lab.ravel()[at_px[ring[sel]]] = at_g[sel]
    dim = near & ~lit
    lab[dim] = grown[dim]
    return lab


def _full(lab: np.ndarray, fr: _Frame, k: int, origin: tuple[int, int], shape: tuple[int, int]) -> np.ndarray:
    """A sub-grid label image of detection ``k`` at full resolution, on its crop (nearest sub-grid pixel)."""
    sx, sy, _ = fr.cut[k]
    sx, sy = sx + fr.wx, sy + fr.wy
    x0, y0 = origin
    rows = np.clip((y0 + np.arange(shape[0]) + fr.st // 2) // fr.st - sy, 0, lab.shape[0] - 1)
    cols = np.clip((x0 + np.arange(shape[1]) + fr.st // 2) // fr.st - sx, 0, lab.shape[1] - 1)
    return lab.take(rows, axis=0).take(cols, axis=1)  # rows, then columns: no 2-D fancy index


def split_colours(inst: Instances, image: np.ndarray | None, cfg: ColourConfig = ColourConfig()) -> Instances:
    """``inst`` with each detection's parts of another colour (see the module doc) split off as instances of
    their own; ``image`` is the frame (BGR uint8 of the instances' image shape); None: nothing to split by."""
    if not cfg.enabled or image is None or not len(inst):
        return inst
    if image.shape[:2] != tuple(inst.image_shape) or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"colour split: need a BGR image of {tuple(inst.image_shape)}, got shape {image.shape}")
    area = np.fromiter((cv2.countNonZero(m.view(np.uint8)) for m in inst.masks), np.int64, len(inst))
    h, w = inst.image_shape
    b = inst.boxes
    cut = (b[:, 0] <= 0) | (b[:, 1] <= 0) | (b[:, 2] >= w) | (b[:, 3] >= h)  # a plant entering or leaving the view
    which = np.flatnonzero((area >= max(cfg.min_body_px, 2 * cfg.min_area_px)) & ~cut)
    if which.size == 0:
        return inst
    fr = _Frame(image, inst, which, cfg)
    if fr.of.size == 0:
        return inst
    model = _models(fr, len(which), cfg)
    masks: list[np.ndarray] = list(inst.masks)
    origins: list[tuple[int, int]] = [(int(x), int(y)) for x, y in inst.origins]
    src: list[int] = list(range(len(inst)))
    changed = False
    for j in np.flatnonzero(model.odd):
        lab = _pieces(fr, int(j), model, cfg)
        if lab is None:
            continue
        k = int(which[j])
        mk = inst.masks[k]
        full = np.where(mk, _full(lab, fr, int(j), origins[k], mk.shape), 0)
        if not full.any():
            continue
        changed = True
        masks[k] = mk & (full == 0)
        for g in range(1, int(full.max()) + 1):
            masks.append(full == g)
            origins.append(origins[k])
            src.append(k)
    if not changed:
        return inst
    idx = np.asarray(src, np.int64)
    return Instances.from_crops(masks, origins, inst.image_shape, inst.scores[idx], inst.classes[idx])
