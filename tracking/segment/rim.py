"""Full-resolution instance masks from the segmenter's work-resolution pieces (step 7 of
:mod:`tracking.segment.exg`): a piece's inside is plant at both resolutions; only its rim (2 work pixels
wide: its outline and the background pixels next to it) is re-tested at full resolution.

Two ways to the same masks:

- :func:`block_masks`, when the full-resolution frame is exactly ``k`` (a power of two) times the work one
  (the default half scale on even-sized frames): the rim of every piece is found in one pass over the work
  labels, only its full-resolution pixels (k x k blocks) are tested (by the index or by half cover), and
  each mask is cut from one upsampled label image.
- :func:`crop_masks` otherwise (any scale): piece by piece, on its own crop.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracking.instances import Instances

_K3 = np.ones((3, 3), np.uint8)
_NN = cv2.INTER_NEAREST


@dataclass(frozen=True)
class PixelTest:
    """Which full-resolution pixels are plant: the segmenter's index rules on (..., 3) BGR uint8 arrays."""

    weights: tuple[float, float, float]  # of R, G, B
    dark_floor: int
    min_brightness: int
    green_over_blue: bool

    def plant(self, bgr: np.ndarray, t: float) -> np.ndarray:
        """Bool per pixel: index above ``t`` and bright enough.

        index > t  <=>  wB B + wG G + wR R > t max(B + G + R, dark_floor): no division (and no BLAS call).
        """
        wr, wg, wb = (np.float32(v) for v in self.weights)
        f = bgr.astype(np.float32)
        b, g, r = f[..., 0], f[..., 1], f[..., 2]
        total = b + g + r
        out = b * wb + g * wg + r * wr > np.float32(t) * np.maximum(total, np.float32(self.dark_floor))
        out &= total >= self.min_brightness
        if self.green_over_blue:
            out &= g > b
        return out

    def covered(self, bgr: np.ndarray, need: np.ndarray) -> np.ndarray:
        """Bool per pixel: un-normalised index L above ``need`` (same shape), bright, G > B."""
        wr, wg, wb = (np.float32(v) for v in self.weights)
        f = bgr.astype(np.float32)
        b, g, r = f[..., 0], f[..., 1], f[..., 2]
        out = b * wb + g * wg + r * wr > need
        out &= b + g + r >= self.min_brightness
        if self.green_over_blue:
            out &= g > b
        return out


@dataclass(frozen=True)
class Cover:
    """Work-resolution inputs of the rim's half-cover test: un-normalised index L (float32), leaf inside its
    outline and ground, neither leaf nor the leaf's outline (uint8 0/1), the box size and the cover share."""

    lin: np.ndarray
    inside: np.ndarray
    ground: np.ndarray
    k: int
    share: float


def cover_maps(lin: np.ndarray, veg: np.ndarray, box: int, share: float) -> Cover:
    """What the rim's half-cover test needs (see :func:`cover_need`); ``box`` in work pixels (< 3: the crop)."""
    inside = cv2.erode(veg, _K3)  # leaf, clear of its outline
    ground = 1 - cv2.dilate(veg, _K3)  # neither leaf nor the mixed pixels at its outline
    return Cover(lin, inside, ground, box, share)


def _box_mean(values: np.ndarray, where: np.ndarray, k: int) -> np.ndarray | None:
    """Mean of float32 ``values`` over the ``where`` (uint8 0/1) pixels in a k × k box around each pixel; their
    mean over the crop where a box holds none; None where the crop holds none."""
    if not where.any():
        return None
    den = where.astype(np.float32)
    num = cv2.multiply(values, den)
    total = cv2.sumElems(den)[0]
    n = cv2.boxFilter(num, -1, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)
    d = cv2.boxFilter(den, -1, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)
    mean = cv2.divide(n, d)  # 0 where d is 0
    np.copyto(mean, np.float32(cv2.sumElems(num)[0] / total), where=d < 0.5)
    return mean


def cover_need(cover: Cover, sy: slice, sx: slice, size: tuple[int, int]) -> np.ndarray | None:
    """Full-resolution map, over the crop ``size`` of work pixels (``sy``, ``sx``), of the un-normalised index
    L = wB B + wG G + wR R a pixel needs to be at least ``share`` leaf: that share of the way from the ground's
    mean L to the leaf's over the crop (window 0: cheap) or in a window box around it (the crop's means where
    the box holds none; sharper, about 1-2 ms a frame more). None where the crop, with the box's reach around
    it, has no ground or no leaf."""
    r = cover.k // 2
    hh, ww = cover.inside.shape
    y0, y1, x0, x1 = max(sy.start - r, 0), min(sy.stop + r, hh), max(sx.start - r, 0), min(sx.stop + r, ww)
    v = (slice(y0, y1), slice(x0, x1))
    c = cover.share
    if cover.k < 3:  # the crop's means
        inside, ground = cover.inside[v], cover.ground[v]
        if not inside.any() or not ground.any():
            return None
        m_in, m_out = cv2.mean(cover.lin[v], inside)[0], cv2.mean(cover.lin[v], ground)[0]
        return np.full((size[1], size[0]), m_out + c * (m_in - m_out), np.float32)
    l_in = _box_mean(cover.lin[v], cover.inside[v], cover.k)
    l_out = _box_mean(cover.lin[v], cover.ground[v], cover.k)
    if l_in is None or l_out is None:
        return None
    need = cv2.addWeighted(l_in, c, l_out, 1.0 - c, 0.0)[sy.start - y0 : sy.stop - y0, sx.start - x0 : sx.stop - x0]
    return cv2.resize(need, size, interpolation=cv2.INTER_NEAREST)  # upsampled as the rim is


def _crop_means(cover: Cover, s0: np.ndarray, s1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean L of the leaf and of the ground in each crop (work pixels ``s0[i]`` to ``s1[i]``, x, y) with the
    box's reach around it, as :func:`cover_need` takes them: two (n,) float64, NaN where the crop has none."""
    r = cover.k // 2 if cover.k >= 3 else 0
    hh, ww = cover.inside.shape
    lo, hi = np.maximum(s0 - r, 0), np.minimum(s1 + r, [ww, hh])
    m_in, m_out = np.full(len(s0), np.nan), np.full(len(s0), np.nan)
    for i, (x0, y0, x1, y1) in enumerate(np.concatenate([lo, hi], axis=1).tolist()):
        v = (slice(y0, y1), slice(x0, x1))
        inside, ground = cover.inside[v], cover.ground[v]
        if cv2.countNonZero(inside) and cv2.countNonZero(ground):
            m_in[i], m_out[i] = cv2.mean(cover.lin[v], inside)[0], cv2.mean(cover.lin[v], ground)[0]
    return m_in, m_out


def block_needs(
    cover: Cover, s0: np.ndarray, s1: np.ndarray, ry: np.ndarray, rx: np.ndarray, j: np.ndarray
) -> np.ndarray:
    """:func:`cover_need` at work pixels (``ry``, ``rx``) of crops ``j`` (1-based rows of ``s0``, ``s1``) at once:
    (n,) float32, NaN where the crop has no leaf or no ground (the index test then). A window's box sums come
    from box filters over the rim's extent: a box around a crop pixel lies inside the crop's reach, so they are
    the crop's sums."""
    m_in, m_out = _crop_means(cover, s0, s1)
    c = cover.share
    if cover.k < 3:
        return np.concatenate([[np.nan], m_out + c * (m_in - m_out)])[j].astype(np.float32)
    r, box = cover.k // 2, (cover.k, cover.k)
    hh, ww = cover.lin.shape
    y0, x0 = max(int(ry.min()) - r, 0), max(int(rx.min()) - r, 0)  # the rim's boxes, not the whole frame
    v = (slice(y0, min(int(ry.max()) + r + 1, hh)), slice(x0, min(int(rx.max()) + r + 1, ww)))
    at = (ry - y0, rx - x0)
    means = []
    for where, fallback in ((cover.inside, m_in), (cover.ground, m_out)):
        part = np.zeros(where[v].shape, np.float32)
        cv2.copyTo(cover.lin[v], where[v], part)  # L on those pixels, 0 elsewhere
        n = cv2.boxFilter(part, -1, box, normalize=False, borderType=cv2.BORDER_CONSTANT)[at]
        d = cv2.boxFilter(where[v], cv2.CV_32S, box, normalize=False, borderType=cv2.BORDER_CONSTANT)[at]
        mean = cv2.divide(n, d.astype(np.float32)).ravel()
        np.copyto(mean, np.concatenate([[np.nan], fallback])[j].astype(np.float32), where=d.ravel() == 0)
        means.append(mean)
    need = cv2.addWeighted(means[0], c, means[1], 1.0 - c, 0.0).ravel()
    need[np.isnan(m_in[j - 1]) | np.isnan(m_out[j - 1])] = np.nan
    return need


def block_factor(image_shape: tuple[int, int], work_shape: tuple[int, int], n: int) -> int:
    """k where the full frame is exactly k x the work frame, k 2, 4 or 8 (the crops' nearest-neighbour
    upsampling is then pixel repetition, the same for a crop as for the frame), and ``n`` labels fit uint16;
    else 0 (:func:`crop_masks`)."""
    (h, w), (sh, sw) = image_shape, work_shape
    k = h // sh if sh else 0
    if k < 2 or k > 8 or k & (k - 1) or h != k * sh or w != k * sw or n >= 65535:
        return 0
    return k


def block_masks(
    image: np.ndarray,
    labels: np.ndarray,
    boxes: np.ndarray,
    keep: np.ndarray,
    k: int,
    t: float,
    test: PixelTest,
    cover: Cover | None = None,
) -> Instances:
    """The masks of :func:`crop_masks` (index or half-cover rim test) for a frame exactly ``k`` x the work
    ``labels`` (:func:`block_factor`), from whole-frame passes: a piece pixel is inside where its 3 x 3
    neighbourhood holds its label only; a rim pixel of piece i is a piece pixel that is not inside, or a
    background pixel whose largest neighbouring label is i."""
    h, w = image.shape[:2]
    sh, sw = labels.shape
    lab = labels if labels.dtype == np.uint8 else labels.astype(np.uint16, copy=False)
    hi, lo = cv2.dilate(lab, _K3), cv2.erode(lab, _K3)  # border pixels: neighbours in the image only
    inner = cv2.bitwise_and(cv2.compare(lo, hi, cv2.CMP_EQ), (lo > 0).view(np.uint8))  # 1: lo == hi == label > 0
    dense = np.zeros(max(keep.size, 256), np.uint8 if keep.sum() < 255 else np.uint16)  # kept pieces as 1, 2, ...
    dense[: keep.size][keep] = np.arange(1, int(keep.sum()) + 1)
    grown = lab.copy()
    np.copyto(grown, hi, where=lab == 0)  # a background pixel: its largest neighbouring label
    kept = cv2.LUT(grown, dense) if lab.dtype == dense.dtype == np.uint8 else np.take(dense, grown)  # piece or 0
    rim = ((kept > 0) & (inner == 0)).view(np.uint8)  # the rest of a piece and the background beside it
    core = kept * inner  # the kept piece of each inside pixel
    sel = boxes[keep]
    s0 = np.maximum(sel[:, :2] - 1, 0)  # each piece's crop: its box and a work pixel around it
    s1 = np.minimum(sel[:, 2:] + 1, [sw, sh])
    cw, ch = (k * (s1 - s0)).T  # full-resolution crop sizes
    ends = np.cumsum(cw * ch)
    buf = np.empty(int(ends[-1]), np.uint8)  # the crops, one after the other
    crops = []
    for i, (x0, y0, x1, y1, e) in enumerate(np.concatenate([s0, s1, ends[:, None]], axis=1).tolist(), 1):
        crop = buf[e - k * k * (x1 - x0) * (y1 - y0) : e].reshape(k * (y1 - y0), k * (x1 - x0))
        cv2.resize((core[y0:y1, x0:x1] == i).view(np.uint8), crop.shape[::-1], crop, interpolation=_NN)
        crops.append(crop)
    pts = cv2.findNonZero(rim)
    if pts is not None:  # test the rim's k x k blocks at full resolution, into their crops
        rx, ry = pts.reshape(-1, 2).T.astype(np.intp)
        # a block's rows are k pixels side by side, in the image and in its crop: moved k pixels (a word) at a time
        word = np.dtype(f"u{k}")
        rows = np.ascontiguousarray(image).reshape(h * sw, 3 * k)
        dy = np.arange(k, dtype=np.intp)
        px = np.take(rows, (k * sw * ry + rx)[:, None] + dy * sw, axis=0)  # (blocks, k rows, k pixels)
        # by kept piece (1, 2, ...): the words of a crop row, and where block (0, 0) would start in the buffer
        stride = np.concatenate([[0], cw // k])
        origin = np.concatenate([[0], (ends - cw * ch) // k - s0[:, 1] * cw - s0[:, 0]])
        j = kept[ry, rx]
        at = (origin[j] + ry * k * stride[j] + rx)[:, None] + dy * stride[j, None]
        flat = px.reshape(-1, 3)
        if cover is None:
            plant = test.plant(flat, t)
        else:  # each block's piece's need; the index test where its crop has no leaf or no ground
            need = np.repeat(block_needs(cover, s0, s1, ry, rx, j), k * k)
            plant = test.covered(flat, need)
            if (bad := np.isnan(need)).any():
                plant[bad] = test.plant(flat[bad], t)
        np.put(buf.view(word), at, plant.view(word))
    masks, origins = [], []
    for crop, (x0, y0) in zip(crops, (k * s0).tolist(), strict=True):
        x, y, cw, ch = cv2.boundingRect(crop)
        if cw and ch:
            masks.append(crop[y : y + ch, x : x + cw].copy().view(bool))  # its own memory, not the shared buffer
            origins.append((x0 + x, y0 + y))
    return Instances.from_crops(masks, origins, (h, w))


def crop_masks(
    image: np.ndarray,
    labels: np.ndarray,
    boxes: np.ndarray,
    keep: np.ndarray,
    fxy: tuple[float, float],
    t: float,
    test: PixelTest,
    refine: bool,
    cover: Cover | None = None,
) -> Instances:
    """Full-resolution box-cropped masks of the kept work-resolution pieces ``labels`` (each inside its
    row of ``boxes``; the crops are tightened by :meth:`Instances.from_crops`), piece by piece.

    With ``refine``, only a piece's rim (2 work pixels wide) is tested at full resolution: its
    inside is plant at both resolutions, and the rim also takes in plant pixels just outside it.
    """
    h, w = image.shape[:2]
    sh, sw = labels.shape
    fx, fy = fxy
    same = (sh, sw) == (h, w)
    refine = refine and not same
    grown = labels
    if refine:
        lab = labels.astype(np.uint16) if labels.max() < 65535 else labels.astype(np.float32)
        grown = np.where(labels > 0, labels, cv2.dilate(lab, _K3).astype(np.int32))
    masks, origins = [], []
    for i in np.flatnonzero(keep):
        bx0, by0, bx1, by1 = (int(v) for v in boxes[i])
        if same:
            masks.append(labels[by0:by1, bx0:bx1] == i)
            origins.append((bx0, by0))
            continue
        sx0, sx1 = max(bx0 - 1, 0), min(bx1 + 1, sw)
        sy0, sy1 = max(by0 - 1, 0), min(by1 + 1, sh)
        x0, x1 = int(round(sx0 / fx)), min(int(round(sx1 / fx)), w)
        y0, y1 = int(round(sy0 / fy)), min(int(round(sy1 / fy)), h)
        size = (x1 - x0, y1 - y0)
        if not refine:
            piece = (labels[sy0:sy1, sx0:sx1] == i).view(np.uint8)
            masks.append(cv2.resize(piece, size, interpolation=cv2.INTER_NEAREST).view(bool))
            origins.append((x0, y0))
            continue
        outer = (grown[sy0:sy1, sx0:sx1] == i).view(np.uint8)
        inner = cv2.erode((labels[sy0:sy1, sx0:sx1] == i).view(np.uint8), _K3)
        m = cv2.resize(inner, size, interpolation=cv2.INTER_NEAREST).view(bool)
        rim = cv2.resize(outer - inner, size, interpolation=cv2.INTER_NEAREST).view(bool)
        crop = image[y0:y1, x0:x1]
        need = None if cover is None else cover_need(cover, slice(sy0, sy1), slice(sx0, sx1), size)
        plant = test.plant(crop, t) if need is None else test.covered(crop, need)
        m |= rim & plant  # the rim is outside the inside
        masks.append(m)
        origins.append((x0, y0))
    return Instances.from_crops(masks, origins, (h, w))
