"""The robot's motion over one pass: true camera poses per recorded frame, odometry with noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from replay.simulate.config import CAMERA_OFFSET_ALONG_M, FPS, ODOM_PER_FRAME, SimConfig

T0_NS = 1_750_000_000 * 1_000_000_000  # drive start (2025-06-15), fixed so drives are reproducible
FRAME_NS = 1_000_000_000 / FPS
SUBSTEPS = 8  # integration steps per camera frame


@dataclass(frozen=True, eq=False)
class Trajectory:
    """True camera poses of the recorded frames, and the odometry the robot logged.

    ``along``/``across`` are the camera centre on the ground in metres (across positive to
    the image right), ``yaw`` in radians (positive = counter-clockwise seen from above).
    """

    t_ns: np.ndarray  # (K,) int64, recorded frames only
    sched: np.ndarray  # (K,) int64, index in the 15 FPS schedule (gaps = dropped frames)
    along: np.ndarray
    across: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray  # (K,) signed along-speed, m/s
    dropped: int
    odom_t_ns: np.ndarray  # (M,) int64
    odom_xyyaw: np.ndarray  # (M, 3) base pose, ROS convention: x forward (= along), y left (= -across)
    odom_speed: np.ndarray  # (M,) forward speed the odometry reports

    def __len__(self) -> int:
        return len(self.t_ns)


def _smooth_noise(
    rng: np.random.Generator, t: np.ndarray, amp: float, f_lo: float, f_hi: float, n: int = 4
) -> np.ndarray:
    """A smooth zero-mean random signal: a few sinusoids of random frequency and phase."""
    freqs = rng.uniform(f_lo, f_hi, n)
    phases = rng.uniform(0, 2 * np.pi, n)
    weights = rng.uniform(0.5, 1.0, n)
    weights /= weights.sum()
    return amp * (weights[None, :] * np.sin(2 * np.pi * freqs[None, :] * t[:, None] + phases[None, :])).sum(1)


def _schedule(rng: np.random.Generator, frames: int, drop_rate: float) -> np.ndarray:
    """Schedule indices of the recorded frames: a dropped frame is never the first nor next to another."""
    n = int(frames * (1 + 3 * drop_rate)) + 8
    drops = rng.random(n) < drop_rate
    drops[0] = False
    drops[1:] &= ~drops[:-1]
    return np.flatnonzero(~drops)[:frames].astype(np.int64)


def _profile(motion: str, t: np.ndarray, duration: float) -> np.ndarray:
    """Speed as a fraction of cruise speed: forward, or forward, slow, reverse and back past the start."""
    if motion == "forward":
        return np.ones_like(t)
    t_turn = 0.42 * duration
    turn = float(np.clip(0.10 * duration, 0.5, 1.6))
    x = np.clip((t - t_turn) / turn, 0.0, 1.0)
    return np.cos(np.pi * x)


def make_trajectory(cfg: SimConfig, rng: np.random.Generator, t0_ns: int = T0_NS) -> Trajectory:
    sched = _schedule(rng, cfg.frames, cfg.drop_rate)
    n_sched = int(sched[-1]) + 1
    duration = n_sched / FPS
    # fine time grid over the whole schedule, integrated by the trapezoid rule
    n_fine = n_sched * SUBSTEPS + 1
    t = np.arange(n_fine) / (FPS * SUBSTEPS)
    speed = cfg.speed_mps * _profile(cfg.motion, t, duration) * (1.0 + _smooth_noise(rng, t, 0.06, 0.08, 0.6))
    dt = 1.0 / (FPS * SUBSTEPS)
    along = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)])
    across = _smooth_noise(rng, t, 0.018, 0.02, 0.15) + rng.uniform(-0.01, 0.01) * t / max(duration, 1.0)
    across -= across[0]
    yaw = _smooth_noise(rng, t, np.deg2rad(0.6), 0.05, 0.4)

    fine_idx = sched * SUBSTEPS
    jitter = rng.integers(-300_000, 300_001, len(sched))  # +-0.3 ms of capture jitter
    t_ns = t0_ns + np.round(sched * FRAME_NS).astype(np.int64) + jitter
    t_ns[0] = t0_ns

    # odometry: base pose = camera pose minus the camera's lever arm, with scale error, drift and jitter
    n_odom = (n_sched - 1) * ODOM_PER_FRAME + 1
    odom_fine = np.arange(n_odom) * (SUBSTEPS // ODOM_PER_FRAME)
    odom_t_ns = t0_ns + np.round(np.arange(n_odom) * FRAME_NS / ODOM_PER_FRAME).astype(np.int64)
    a, c, y = along[odom_fine], across[odom_fine], yaw[odom_fine]
    base_x = a - CAMERA_OFFSET_ALONG_M * np.cos(y)
    base_left = -c - CAMERA_OFFSET_ALONG_M * np.sin(y)
    scale = 1.0 + rng.normal(0.0, 0.01)
    travelled = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(a)))])
    noise_x = base_x[0] + (base_x - base_x[0]) * scale + rng.normal(0, 0.002, n_odom)
    noise_y = base_left + 0.004 * travelled * rng.normal() + rng.normal(0, 0.002, n_odom)
    noise_yaw = y + 0.002 * travelled * rng.normal() + rng.normal(0, 0.001, n_odom)
    odom = np.stack([noise_x, noise_y, noise_yaw], 1)
    odom_speed = speed[odom_fine] * scale + rng.normal(0, 0.005, n_odom)
    return Trajectory(
        t_ns=t_ns,
        sched=sched,
        along=along[fine_idx],
        across=across[fine_idx],
        yaw=yaw[fine_idx],
        speed=speed[fine_idx],
        dropped=int(n_sched - len(sched)),
        odom_t_ns=odom_t_ns,
        odom_xyyaw=odom,
        odom_speed=odom_speed,
    )
