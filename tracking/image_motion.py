"""Ego-motion from the images: windowed phase correlation of a downscaled grey frame against a keyframe.

The conventions are :mod:`tracking.motion`'s: driving forward moves plants down the image (``dy_px > 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import scipy.fft

from tracking.errors import InputError
from tracking.motion import Motion


@dataclass(frozen=True)
class ImageMotionConfig:
    """Windowed phase correlation of a downscaled grey frame against a keyframe.

    - ``scale``: downscale factor before correlating (0.25: 810x1080 -> 202x270).
    - ``roi_x``, ``roi_y``: the part of the image used, as fractions (drops the robot's wheels at the sides).
    - ``peak_sigma_px``: width of the correlation peak after the spectral low-pass, in downscaled px
      (a Gaussian peak makes the 3-point sub-pixel fit nearly unbiased).
    - ``min_confidence``: below it, the shift is replaced by the previous velocity times the time step.
    - ``peak_good``: normalised correlation peak that counts as confidence 1.
    - ``keyframe_shift_frac``: a new keyframe once the shift since the keyframe exceeds this fraction of the
      ROI height (0: correlate consecutive frames). Measuring against a keyframe stops per-frame errors
      from accumulating while the robot is slow or standing still.
    - ``max_speed_px_s``: shifts faster than this are rejected (full-res px per second).
    - ``estimate_yaw``: also estimate rotation from the top and bottom halves' horizontal shifts.
    - ``yaw_sign``: maps the image rotation (from +x towards +y) to the camera's yaw change.
    - ``fps``: frame rate assumed when frames come without timestamps.
    """

    scale: float = 0.25
    roi_x: tuple[float, float] = (0.15, 0.85)
    roi_y: tuple[float, float] = (0.0, 1.0)
    peak_sigma_px: float = 1.0
    min_confidence: float = 0.15
    peak_good: float = 0.5
    keyframe_shift_frac: float = 0.12
    max_speed_px_s: float = 1500.0
    estimate_yaw: bool = True
    yaw_sign: float = 1.0
    fps: float = 15.0

    def __post_init__(self) -> None:
        if not 0.05 <= self.scale <= 1.0:
            raise ValueError(f"scale must be in [0.05, 1], got {self.scale}")
        for name in ("roi_x", "roi_y"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo < hi <= 1.0:
                raise ValueError(f"{name} must be (lo, hi) with 0 <= lo < hi <= 1, got {(lo, hi)}")
        for name in ("fps", "max_speed_px_s", "peak_good", "peak_sigma_px"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(f"min_confidence must be in [0, 1], got {self.min_confidence}")
        if not 0.0 <= self.keyframe_shift_frac < 1.0:
            raise ValueError(f"keyframe_shift_frac must be in [0, 1), got {self.keyframe_shift_frac}")
        if self.yaw_sign not in (-1.0, 1.0):
            raise ValueError(f"yaw_sign must be -1 or 1, got {self.yaw_sign}")


@dataclass(frozen=True, slots=True)
class _Shift:
    dx: float  # downscaled px
    dy: float
    peak: float  # normalised correlation peak in [0, 1]


class _Correlator:
    """Phase correlation of fixed-size patches: window, spectrum, Gaussian low-pass, 3-point fit.

    Both methods take a batch of patches (or spectra) on the leading axis: one FFT call for all of them.
    """

    def __init__(self, shape: tuple[int, int], peak_sigma_px: float) -> None:
        h, w = shape
        self.shape = shape
        self.window = np.outer(np.hanning(h), np.hanning(w)).astype(np.float32)
        fy = np.fft.fftfreq(h)[:, None]
        fx = np.fft.rfftfreq(w)[None, :]
        sigma_f = 1.0 / (2.0 * math.pi * peak_sigma_px)
        lowpass = np.exp(-(fx**2 + fy**2) / (2.0 * sigma_f**2))
        # normalised over the two-sided spectrum, so that a perfect shift gives a peak of exactly 1
        full = np.exp(-(np.fft.fftfreq(w)[None, :] ** 2 + fy**2) / (2.0 * sigma_f**2))
        self.lowpass = (lowpass / full.mean()).astype(np.float32)

    def spectra(self, patches: np.ndarray) -> np.ndarray:
        """(n, h, w) patches -> (n, h, w // 2 + 1) phase-only spectra (magnitude 1) of the windowed,
        mean-free patches. The cross-power spectrum of two frames is then a product: each frame's
        spectrum is normalised once, not once per pair."""
        p = patches - patches.mean(axis=(1, 2), keepdims=True)
        p *= self.window
        spec = scipy.fft.rfft2(p)
        inv = np.abs(spec)
        inv += np.float32(1e-12)
        spec *= np.reciprocal(inv, out=inv)  # complex times real: 3x faster than a complex division
        return spec

    def reference(self, spectra: np.ndarray) -> np.ndarray:
        """A keyframe's :meth:`spectra` made ready for :meth:`shifts`: conjugated and low-passed."""
        ref = np.conj(spectra)
        ref *= self.lowpass
        return ref

    def shifts(self, ref: np.ndarray, cur: np.ndarray) -> list[_Shift]:
        """For each :meth:`reference` and :meth:`spectra`, the shift d such that ``cur(x) ~ ref(x - d)``."""
        surf = scipy.fft.irfft2(ref * cur, s=self.shape)
        w = self.shape[1]
        peaks = surf.reshape(len(surf), -1).argmax(axis=1)
        return [self._fitted(sk, *divmod(int(i), w)) for sk, i in zip(surf, peaks, strict=True)]

    def _fitted(self, surf: np.ndarray, iy: int, ix: int) -> _Shift:
        """The sub-pixel shift of the correlation peak at (iy, ix) from its 4 neighbours."""
        h, w = self.shape
        peak = float(surf[iy, ix])

        def fit(m: float, c: float, p: float) -> float:
            m, c, p = (math.log(max(v, 1e-6)) for v in (m, c, p))
            den = m - 2.0 * c + p
            return 0.0 if den >= 0 else max(-0.5, min(0.5, 0.5 * (m - p) / den))

        sy = fit(surf[(iy - 1) % h, ix], peak, surf[(iy + 1) % h, ix])
        sx = fit(surf[iy, (ix - 1) % w], peak, surf[iy, (ix + 1) % w])
        dy = iy + sy
        dx = ix + sx
        if dy > h / 2:
            dy -= h
        if dx > w / 2:
            dx -= w
        return _Shift(float(dx), float(dy), max(0.0, min(1.0, peak)))


def _fast_len(n: int, even: bool = False) -> int:
    """The largest m <= n whose FFT is fast (and, with ``even``, m/2 too)."""
    for m in range(n, 0, -1):
        if scipy.fft.next_fast_len(m, real=True) == m and (
            not even or (m % 2 == 0 and scipy.fft.next_fast_len(m // 2, real=True) == m // 2)
        ):
            return m
    return n


class ImageMotionEstimator:
    """Per-frame ground shift from the images alone (no odometry).

    ``update(frame_bgr, t_ns)`` returns the :class:`Motion` since the previous frame. Dropped frames show as
    a longer time step: the measured shift is the whole shift; the fall-back scales the last velocity by
    the time step. Without timestamps, frames are assumed ``1 / fps`` apart.
    """

    def __init__(self, config: ImageMotionConfig | None = None) -> None:
        self.config = config or ImageMotionConfig()
        self._corr: _Correlator | None = None
        self._halves: _Correlator | None = None
        self._image_shape: tuple[int, int] | None = None
        self._roi = (0, 0, 0, 0)  # patch y0, x0, height, width in downscaled px (see _window)
        self.reset()

    def reset(self) -> None:
        self._key: tuple[np.ndarray, np.ndarray] | None = None  # the keyframe's spectra (see _reference)
        self._since_key = (0.0, 0.0, 0.0)  # dx, dy (full px), image rotation (rad) since the keyframe
        self._t_prev: int | None = None
        self._velocity = (0.0, 0.0, 0.0)  # px/s, px/s, rad/s
        self._n = 0

    def _window(self, h: int, w: int) -> tuple[int, int, int, int]:
        """The patch (y0, x0, height, width) in downscaled px of an h x w frame: the ROI, cut to FFT-friendly
        sizes (2, 3, 5 factors), with an even height so the two halves are equal and fast too."""
        cfg = self.config
        sh, sw = int(h * cfg.scale), int(w * cfg.scale)  # whole blocks only (see _patch)
        y0, y1 = int(round(cfg.roi_y[0] * sh)), int(round(cfg.roi_y[1] * sh))
        x0, x1 = int(round(cfg.roi_x[0] * sw)), int(round(cfg.roi_x[1] * sw))
        ph, pw = _fast_len(y1 - y0, even=True), _fast_len(x1 - x0)
        y0, x0 = y0 + (y1 - y0 - ph) // 2, x0 + (x1 - x0 - pw) // 2
        return y0, x0, ph, pw

    def _patch(self, frame_bgr: np.ndarray) -> np.ndarray:
        """The grey, downscaled patch of a frame (float32). With a scale of 1/2, 1/4, 1/8, ... the ROI is cut
        from the colour frame first and halved with INTER_AREA (OpenCV's fast exact-2x path) until it is
        small, then converted to grey: the same pixels as grey-then-resize, up to rounding, at half the
        cost. Other scales resize the whole grey frame."""
        cfg = self.config
        h, w = frame_bgr.shape[:2]
        if self._image_shape != (h, w):
            self._image_shape = (h, w)
            self._key = None
            self._corr = None
            self._roi = self._window(h, w)
        y0, x0, ph, pw = self._roi
        if ph < 16 or pw < 16:
            raise InputError(
                f"image motion needs larger frames: a {h}x{w} image leaves a {max(pw, 0)}x{max(ph, 0)} px "
                "window at its scale (use --motion none or odometry)"
            )
        halvings = math.log2(1.0 / cfg.scale)
        if halvings == round(halvings):
            k = 2 ** int(halvings)
            small = frame_bgr[y0 * k : (y0 + ph) * k, x0 * k : (x0 + pw) * k]
            for i in range(int(halvings), 0, -1):
                small = cv2.resize(small, (pw << (i - 1), ph << (i - 1)), interpolation=cv2.INTER_AREA)
            patch = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY) if small.ndim == 3 else small
        else:
            grey = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY) if frame_bgr.ndim == 3 else frame_bgr
            small = cv2.resize(grey, None, fx=cfg.scale, fy=cfg.scale, interpolation=cv2.INTER_AREA)
            patch = small[y0 : y0 + ph, x0 : x0 + pw]
        patch = patch.astype(np.float32)
        if self._corr is None:
            self._corr = _Correlator(patch.shape, cfg.peak_sigma_px)
            self._halves = _Correlator((patch.shape[0] // 2, patch.shape[1]), cfg.peak_sigma_px)
        return patch

    def _spectra(self, patch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The whole patch's spectrum (1, h, w') and, for the yaw, its two halves' (2, h/2, w')."""
        assert self._corr is not None and self._halves is not None
        whole = self._corr.spectra(patch[None])
        if not self.config.estimate_yaw:
            return whole, whole[:0]
        half = patch.shape[0] // 2
        return whole, self._halves.spectra(patch[: 2 * half].reshape(2, half, patch.shape[1]))

    def _reference(self, spectra: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """A frame's :meth:`_spectra` as the keyframe's (see :meth:`_Correlator.reference`)."""
        assert self._corr is not None and self._halves is not None
        halves = self._halves.reference(spectra[1]) if len(spectra[1]) else spectra[1]  # none without yaw
        return self._corr.reference(spectra[0]), halves

    def _measure(self, spectra: tuple[np.ndarray, np.ndarray]) -> tuple[float, float, float, float]:
        """Shift (full px) and image rotation since the keyframe, and the correlation peak."""
        assert self._key is not None and self._corr is not None and self._halves is not None
        s = 1.0 / self.config.scale
        (full,) = self._corr.shifts(self._key[0], spectra[0])
        rot = 0.0
        peak = full.peak
        if self.config.estimate_yaw:
            top, bot = self._halves.shifts(self._key[1], spectra[1])
            # a rotation θ (from +x towards +y) about the centre moves the top half by +θh, the bottom by -θh
            baseline = self._corr.shape[0] / 2.0
            consistent = abs(top.dy - bot.dy) < 1.0 and abs(top.dx - bot.dx) < 0.1 * baseline
            if consistent and min(top.peak, bot.peak) > 0.05:
                rot = (top.dx - bot.dx) / baseline
            else:
                rot = self._since_key[2]
                peak *= 0.5 if not consistent else 1.0
        return full.dx * s, full.dy * s, rot, peak

    def update(self, frame_bgr: np.ndarray, t_ns: int | None = None) -> Motion:
        cfg = self.config
        patch = self._patch(frame_bgr)
        spectra = self._spectra(patch)
        if t_ns is None:
            t_ns = int(round(self._n * 1e9 / cfg.fps))
        self._n += 1
        if self._key is None or self._t_prev is None:
            self._key, self._t_prev, self._since_key = self._reference(spectra), t_ns, (0.0, 0.0, 0.0)
            return Motion.none()
        dt = max(t_ns - self._t_prev, 1) / 1e9
        self._t_prev = t_ns
        dx_k, dy_k, rot_k, peak = self._measure(spectra)
        conf = min(1.0, peak / cfg.peak_good)
        dx, dy, rot = dx_k - self._since_key[0], dy_k - self._since_key[1], rot_k - self._since_key[2]
        if math.hypot(dx, dy) > cfg.max_speed_px_s * dt:
            conf = 0.0
        if conf < cfg.min_confidence:
            vx, vy, vr = self._velocity
            dx, dy, rot = vx * dt, vy * dt, vr * dt
            self._since_key = (self._since_key[0] + dx, self._since_key[1] + dy, self._since_key[2] + rot)
        else:
            self._velocity = (dx / dt, dy / dt, rot / dt)
            self._since_key = (dx_k, dy_k, rot_k)
        roi_h = self._corr.shape[0] / cfg.scale if self._corr is not None else 1.0
        if math.hypot(*self._since_key[:2]) > cfg.keyframe_shift_frac * roi_h or conf < cfg.min_confidence:
            self._key, self._since_key = self._reference(spectra), (0.0, 0.0, 0.0)
        return Motion(float(dx), float(dy), float(cfg.yaw_sign * rot), float(conf), "image")
