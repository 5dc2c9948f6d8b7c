"""The robot's own (deliberately imperfect) sprayer: one firing per plant as it passes the nozzle line."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NOZZLE_COUNT = 4
NOZZLE_WIDTH_M = 0.20  # rows (+-0.125..0.15 m) fall in the middle of nozzles 1 and 2
ML_PER_CM2 = 0.01
DOUBLE_DELAY_S = (0.15, 0.40)


@dataclass(frozen=True, eq=False)
class SprayLog:
    t_ns: np.ndarray  # (E,) int64, sorted
    nozzle: np.ndarray  # (E,) int32
    dose_ml: np.ndarray  # (E,) float64
    plant: np.ndarray  # (E,) plant index (into the plant list) each event was meant for
    times_sprayed: np.ndarray  # (P,) int
    passed: np.ndarray  # (P,) bool: the plant's centroid crossed the nozzle line during the drive
    fault: np.ndarray  # (P,) str: "", "missed" or "double"


def nozzle_of(across_rel_m: np.ndarray) -> np.ndarray:
    """Nozzle index covering an across offset from the camera centre (nozzles side by side, centred)."""
    k = np.floor(np.asarray(across_rel_m) / NOZZLE_WIDTH_M + NOZZLE_COUNT / 2).astype(np.int32)
    return np.clip(k, 0, NOZZLE_COUNT - 1)


def simulate_sprayer(
    rng: np.random.Generator,
    t_ns: np.ndarray,
    cam_along: np.ndarray,
    cam_across: np.ndarray,
    centroids: np.ndarray,
    area_cm2: np.ndarray,
    nozzle_offset_m: float,
    fault_rate: float,
) -> SprayLog:
    """Fire once when a plant's centroid first crosses the nozzle line (either direction).

    With ``fault_rate`` r, a pass is missed with probability r/2 and sprayed twice with r/2.
    """
    n = len(centroids)
    nozzle_along = cam_along - nozzle_offset_m
    rel = centroids[:, 0][:, None] - nozzle_along[None, :]  # (P, K): > 0 = plant still ahead of the line
    side0 = np.sign(rel[:, :1])
    crossed = np.sign(rel) != side0
    crossed[:, 0] = False
    passed = crossed.any(1)
    first = np.where(passed, crossed.argmax(1), 0)
    u = rng.random(n)
    fault = np.where(u < fault_rate / 2, "missed", np.where(u < fault_rate, "double", ""))
    fault = np.where(passed, fault, "")
    noise = rng.normal(1.0, 0.03, n)
    delays = rng.uniform(*DOUBLE_DELAY_S, n)
    ev_t, ev_noz, ev_dose, ev_plant = [], [], [], []
    times = np.zeros(n, np.int64)
    tf = t_ns.astype(np.float64)
    for p in np.flatnonzero(passed):
        k = int(first[p])
        r0, r1 = rel[p, k - 1], rel[p, k]
        w = r0 / (r0 - r1) if r0 != r1 else 1.0
        t = tf[k - 1] + w * (tf[k] - tf[k - 1])
        across_cam = cam_across[k - 1] + w * (cam_across[k] - cam_across[k - 1])
        noz = int(nozzle_of(centroids[p, 1] - across_cam))
        dose = round(float(area_cm2[p] * ML_PER_CM2 * noise[p]), 4)
        shots = {"missed": 0, "double": 2}.get(str(fault[p]), 1)
        for s in range(shots):
            ev_t.append(int(round(t + s * delays[p] * 1e9)))
            ev_noz.append(noz)
            ev_dose.append(dose)
            ev_plant.append(p)
        times[p] = shots
    order = np.argsort(np.asarray(ev_t, np.int64), kind="stable")
    return SprayLog(
        t_ns=np.asarray(ev_t, np.int64)[order],
        nozzle=np.asarray(ev_noz, np.int32)[order],
        dose_ml=np.asarray(ev_dose, np.float64)[order],
        plant=np.asarray(ev_plant, np.int64)[order],
        times_sprayed=times,
        passed=passed,
        fault=fault.astype(str),
    )
