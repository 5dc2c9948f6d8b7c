"""COCO compressed RLE strings decoded straight into box crops, with every claim checked first.

A KITTI MOTS line says ``h w rle``: the mask is ``h x w`` pixels whose column-major runs the string
encodes (pycocotools' ``rleFrString`` format: 5 bits a character, a continuation bit, deltas against
the run two back). pycocotools decodes to the full ``h x w`` frame; here the runs are decoded (vectorised)
and checked (non-negative, summing to ``h * w``) and only the columns the object touches are filled, so a
line claiming a huge frame costs what its object covers, never ``h * w``.
"""

from __future__ import annotations

import numpy as np

from tracking.errors import InputError


def counts_of(rle: bytes) -> np.ndarray:
    """The run lengths of a compressed RLE string; ValueError when it is not one."""
    c = np.frombuffer(rle, np.uint8).astype(np.int64) - 48
    if len(c) == 0:
        return np.zeros(0, np.int64)
    if (c < 0).any() or (c > 63).any():
        raise ValueError("characters outside the RLE alphabet")
    more = (c & 0x20) != 0
    if more[-1]:
        raise ValueError("the string ends inside a number")
    last = np.flatnonzero(~more)  # last character of each number
    first = np.concatenate([[0], last[:-1] + 1])
    group = np.repeat(np.arange(len(last)), last - first + 1)
    k = np.arange(len(c)) - first[group]
    if k.max() > 11:
        raise ValueError("a number longer than 12 characters")
    x = np.zeros(len(last), np.int64)
    np.add.at(x, group, (c & 0x1F) << (5 * k))
    neg = (c[last] & 0x10) != 0
    x[neg] |= -1 << (5 * (k[last][neg] + 1))
    out = x.copy()
    out[2::2] = np.cumsum(x[2::2])  # m > 2: x += cnts[m - 2]
    out[3::2] = x[1] + np.cumsum(x[3::2]) if len(x) > 3 else out[3::2]
    if (out < 0).any():
        raise ValueError("a negative run length")
    return out


def check(rle: bytes, h: int, w: int, max_pixels: int) -> None:
    """ValueError unless ``rle`` is a compressed RLE of exactly ``h * w`` pixels, ``h * w <= max_pixels``
    (pycocotools' C code trusts both: a string of other length can hang its merge)."""
    if h <= 0 or w <= 0 or h * w > max_pixels:
        raise ValueError(f"mask size {h}x{w} is not plausible (limit {max_pixels} pixels, VEGETRACK_MAX_PIXELS)")
    total = int(counts_of(rle).sum())
    if total != h * w:
        raise ValueError(f"runs cover {total} pixels, not h*w = {h * w}")


def crop_of(rle: bytes, h: int, w: int, max_span: int) -> tuple[np.ndarray, int, int] | None:
    """(bool crop, x0, y0) of the mask, or None when it is empty; ValueError on an inconsistent string or
    when the columns the object touches hold more than ``max_span`` pixels (nothing is allocated then)."""
    counts = counts_of(rle)
    if int(counts.sum()) != h * w:
        raise ValueError(f"runs cover {int(counts.sum())} pixels, not h*w = {h * w}")
    ends = np.cumsum(counts)
    starts = ends - counts
    ones = (np.arange(len(counts)) % 2 == 1) & (counts > 0)
    if not ones.any():
        return None
    first, last = np.flatnonzero(ones)[[0, -1]]
    c0, c1 = int(starts[first] // h), int((ends[last] - 1) // h)
    base, top = c0 * h, (c1 + 1) * h
    if top - base > max_span:
        raise ValueError(f"the object spans {top - base} pixels of columns, over the {max_span} left to this file")
    lengths = np.clip(ends, base, top) - np.clip(starts, base, top)
    flat = np.repeat(np.arange(len(counts)) % 2 == 1, lengths)  # exactly the columns c0..c1
    cols = flat.reshape(c1 - c0 + 1, h)  # one row per image column
    rows = np.flatnonzero(cols.any(axis=0))
    used = np.flatnonzero(cols.any(axis=1))
    y0, y1, x0, x1 = int(rows[0]), int(rows[-1]), int(used[0]), int(used[-1])
    return np.ascontiguousarray(cols[x0 : x1 + 1, y0 : y1 + 1].T), c0 + x0, y0


def check_budget(where: str, used: int, allowed: int) -> None:
    if used > allowed:
        raise InputError(
            f"{where}: masks claim {used} pixels in all, more than the file's size allows ({allowed}; "
            "VEGETRACK_MAX_RATIO)"
        )
