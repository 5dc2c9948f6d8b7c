"""A constant-velocity Kalman filter on boxes, batched over tracks.

State per track: (cx, cy, w, h, vcx, vcy, vw, vh) in pixels and pixels per frame; measurement: the
box centre and size. All tracks share F, H, Q and R, so predict and update are a few batched matrix
products over the selected rows; F = [[I, I], [0, I]] and H = [I, 0] are applied as block sums and slices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_DIM = 8


@dataclass(frozen=True)
class KalmanConfig:
    """Noise levels (pixels, standard deviations) of the box filter."""

    meas_std_px: float = 3.0  # box centre / size measurement noise
    pos_std_px: float = 2.0  # process noise on position and size, per frame
    vel_std_px: float = 2.0  # process noise on velocity, per frame (robot speed changes, turns)
    init_vel_std_px: float = 30.0  # a new track's velocity is unknown: 0 ± this

    def __post_init__(self) -> None:
        for name in ("meas_std_px", "pos_std_px", "vel_std_px", "init_vel_std_px"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


def xyxy_to_z(boxes: np.ndarray) -> np.ndarray:
    """(K, 4) xyxy -> (K, 4) centre x, centre y, width, height."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    z = np.empty_like(b)
    z[:, :2] = (b[:, :2] + b[:, 2:]) * 0.5
    z[:, 2:] = b[:, 2:] - b[:, :2]
    return z


def z_to_xyxy(z: np.ndarray) -> np.ndarray:
    """(K, 4) centre x, centre y, width, height -> (K, 4) xyxy (negative sizes count as 0)."""
    half = np.maximum(z[:, 2:4], 0.0) * 0.5
    return np.concatenate([z[:, :2] - half, z[:, :2] + half], axis=1)


class BoxKalman:
    """Filter states of many tracks, addressed by row index (rows are never removed)."""

    def __init__(self, config: KalmanConfig | None = None, capacity: int = 64) -> None:
        self.config = config or KalmanConfig()
        c = self.config
        self._q = np.diag([c.pos_std_px**2] * 4 + [c.vel_std_px**2] * 4)
        self._r = np.eye(4) * c.meas_std_px**2
        self._p0 = np.diag([c.meas_std_px**2] * 4 + [c.init_vel_std_px**2] * 4)
        self.mean = np.zeros((capacity, _DIM))
        self.cov = np.zeros((capacity, _DIM, _DIM))
        self.n = 0

    def __len__(self) -> int:
        return self.n

    def add(self, boxes: np.ndarray) -> np.ndarray:
        """New filters at these boxes (velocity 0); returns their row indices."""
        z = xyxy_to_z(boxes)
        k = len(z)
        if self.n + k > len(self.mean):
            cap = max(2 * len(self.mean), self.n + k)
            self.mean = np.concatenate([self.mean, np.zeros((cap - len(self.mean), _DIM))])
            self.cov = np.concatenate([self.cov, np.zeros((cap - len(self.cov), _DIM, _DIM))])
        rows = np.arange(self.n, self.n + k)
        self.n += k
        self.reset(rows, boxes)
        return rows

    def reset(self, rows: np.ndarray, boxes: np.ndarray) -> None:
        """Restart these filters at these boxes with unknown velocity."""
        if len(rows) == 0:  # most frames re-identify none
            return
        z = xyxy_to_z(boxes)
        self.mean[rows] = 0.0
        self.mean[rows, :4] = z
        self.cov[rows] = self._p0

    def predict(self, rows: np.ndarray, shift: np.ndarray | None = None) -> np.ndarray:
        """Advance these filters one frame; returns their predicted boxes (K, 4) xyxy.

        ``shift`` (2,) or (K, 2) is an optional known image motion of the ground (dx, dy) added to
        the predicted centre, for callers that know it (the paper's tracker does not).
        """
        rows = np.asarray(rows, np.intp)
        # F = [[I, I], [0, I]]: F m and F P F^T by blocks, the same sums as the matrix products (F is 0/1)
        m = self.mean[rows]
        m[:, :4] += m[:, 4:]
        if shift is not None:
            m[:, :2] += shift
        self.mean[rows] = m
        p = self.cov[rows]
        p[:, :4] += p[:, 4:]  # F P
        p[:, :, :4] += p[:, :, 4:]  # (F P) F^T
        p += self._q
        self.cov[rows] = p
        return z_to_xyxy(m[:, :4])

    def update(self, rows: np.ndarray, boxes: np.ndarray) -> None:
        """Correct these filters with measured boxes (K, 4) xyxy."""
        rows = np.asarray(rows, np.intp)
        if rows.size == 0:
            return
        z = xyxy_to_z(boxes)
        m, p = self.mean[rows], self.cov[rows]
        s = p[:, :4, :4] + self._r  # H P H^T + R
        pht = p[:, :, :4]  # P H^T
        gain = np.linalg.solve(s, pht.transpose(0, 2, 1)).transpose(0, 2, 1)  # P H^T S^-1 (S symmetric)
        innov = z - m[:, :4]
        self.mean[rows] = m + np.einsum("kij,kj->ki", gain, innov)
        self.cov[rows] = p - gain @ p[:, :4, :]

    def boxes(self, rows: np.ndarray) -> np.ndarray:
        """Current box estimates (K, 4) xyxy."""
        return z_to_xyxy(self.mean[np.asarray(rows, np.intp), :4])

    def velocity(self, rows: np.ndarray) -> np.ndarray:
        """Current centre velocity estimates (K, 2) px/frame."""
        return self.mean[np.asarray(rows, np.intp), 4:6].copy()
