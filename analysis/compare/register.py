"""Robust registration of two plant maps: RANSAC on plant constellations, then least squares.

Rows look periodic along their length, so a hypothesis is scored by how many plants land within a
tight gate of a plant of the other map (after refinement), not by nearest-neighbour distances: a shift
by one plant spacing keeps the rows on top of each other but breaks the irregular parts (gaps, dead
plants, uneven spacing, row ends), and so loses inliers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class RegistrationConfig:
    similarity: bool = True  # else rigid (scale 1)
    gate_m: float = 0.025  # a plant is an inlier within this distance after registration
    pair_tol_m: float = 0.015  # a constellation edge matches one of the other map within this
    max_scale_dev: float = 0.05  # |scale - 1| allowed (odometry scale errors are ~1 %)
    seeds: int = 12  # source plants whose edges to their nearest neighbours are matched
    neighbours: int = 3
    local_radius_m: float = 1.2  # a hypothesis is first scored on the source plants this near its seed
    refine_top: int = 24  # best hypotheses refined by least squares
    min_inliers: int = 6
    min_share: float = 0.75  # inliers / plants of the overlap
    random_seed: int = 0


@dataclass(frozen=True)
class Similarity:
    """``dst = scale * R(angle) @ src + t`` on (along, across) points."""

    scale: float
    angle: float
    t: tuple[float, float]

    def apply(self, p: np.ndarray) -> np.ndarray:
        c, s = np.cos(self.angle), np.sin(self.angle)
        r = self.scale * np.array([[c, -s], [s, c]])
        return np.asarray(p, np.float64) @ r.T + np.asarray(self.t)

    def as_dict(self) -> dict[str, object]:
        c, s = np.cos(self.angle) * self.scale, np.sin(self.angle) * self.scale
        return {
            "scale": self.scale,
            "angle_deg": float(np.rad2deg(self.angle)),
            "t_m": list(self.t),
            "matrix": [[c, -s, self.t[0]], [s, c, self.t[1]]],
        }


IDENTITY = Similarity(1.0, 0.0, (0.0, 0.0))


@dataclass(frozen=True)
class Registration:
    transform: Similarity
    inliers: int
    overlap: int  # plants of the smaller map that lie where the other map has plants
    residual_m: float  # RMS distance of the inliers
    runner_up: int  # inliers of the best hypothesis that differs by more than a plant's size

    @property
    def inlier_share(self) -> float:
        return self.inliers / max(self.overlap, 1)


def fit_similarity(src: np.ndarray, dst: np.ndarray, similarity: bool = True) -> Similarity:
    """Least-squares similarity (Umeyama) or rigid transform mapping ``src`` onto ``dst`` (K, 2)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    u, sv, vt = np.linalg.svd(xd.T @ xs / len(src))
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    r = u @ d @ vt
    var = float((xs**2).sum() / len(src))
    scale = float(np.trace(np.diag(sv) @ d) / var) if similarity and var > 0 else 1.0
    t = mu_d - scale * r @ mu_s
    return Similarity(scale, float(np.arctan2(r[1, 0], r[0, 0])), (float(t[0]), float(t[1])))


def _edge_hypotheses(
    src: np.ndarray, dst: np.ndarray, edges: np.ndarray, cfg: RegistrationConfig
) -> list[tuple[int, np.ndarray]]:
    """Per source edge (i, j): (i, (H, 4) hypotheses scale, angle, tx, ty) from destination edges as long."""
    vb = src[edges[:, 1]] - src[edges[:, 0]]
    db = np.hypot(vb[:, 0], vb[:, 1])
    r_max = float(db.max() * (1 + cfg.max_scale_dev) + cfg.pair_tol_m)
    pairs = cKDTree(dst).query_pairs(r_max, output_type="ndarray")
    if len(pairs) == 0:
        return []
    pairs = np.concatenate([pairs, pairs[:, ::-1]])
    va = dst[pairs[:, 1]] - dst[pairs[:, 0]]
    da = np.hypot(va[:, 0], va[:, 1])
    out = []
    for e in range(len(edges)):
        ok = np.abs(da - db[e]) <= cfg.pair_tol_m + cfg.max_scale_dev * db[e]
        if not ok.any():
            continue
        scale = da[ok] / db[e] if cfg.similarity else np.ones(int(ok.sum()))
        angle = np.arctan2(va[ok, 1], va[ok, 0]) - np.arctan2(vb[e, 1], vb[e, 0])
        c, s = np.cos(angle) * scale, np.sin(angle) * scale
        b = src[edges[e, 0]]
        a = dst[pairs[ok, 0]]
        t = a - np.stack([c * b[0] - s * b[1], s * b[0] + c * b[1]], 1)
        out.append((int(edges[e, 0]), np.column_stack([scale, angle, t])))
    return out


def _count(tree: cKDTree, pts: np.ndarray, h: np.ndarray, gate: float) -> np.ndarray:
    """Inliers of every hypothesis ``h`` (H, 4) for source points ``pts`` (S, 2)."""
    c, s = np.cos(h[:, 1]) * h[:, 0], np.sin(h[:, 1]) * h[:, 0]
    x = c[:, None] * pts[None, :, 0] - s[:, None] * pts[None, :, 1] + h[:, 2:3]
    y = s[:, None] * pts[None, :, 0] + c[:, None] * pts[None, :, 1] + h[:, 3:4]
    d, _ = tree.query(np.stack([x, y], -1).reshape(-1, 2), distance_upper_bound=gate)
    return np.isfinite(d).reshape(len(h), len(pts)).sum(1)


def _pairs(
    src_tree: cKDTree, src: np.ndarray, dst: np.ndarray, tree: cKDTree, tf: Similarity, gate: float
) -> np.ndarray:
    """Mutual nearest neighbours (K, 2) within ``gate`` once ``src`` is moved by ``tf``."""
    d, j = tree.query(tf.apply(src), distance_upper_bound=gate)
    i = np.flatnonzero(np.isfinite(d))
    if len(i) == 0:
        return np.zeros((0, 2), np.int64)
    _, back = src_tree.query(tf_inverse(tf).apply(dst[j[i]]))
    i = i[back == i]
    return np.stack([i, j[i]], 1)


def _refine(
    src: np.ndarray, dst: np.ndarray, tree: cKDTree, tf: Similarity, cfg: RegistrationConfig
) -> tuple[Similarity, int, float]:
    """Least squares on mutual nearest neighbours, growing out from where the hypothesis holds, then tightened."""
    src_tree = cKDTree(src)
    prev = np.zeros((0, 2), np.int64)
    for _ in range(60):  # grow at a loose gate until the inliers stay the same
        pairs = _pairs(src_tree, src, dst, tree, tf, 3 * cfg.gate_m)
        if len(pairs) < 3 or np.array_equal(pairs, prev):
            break
        prev = pairs
        tf = fit_similarity(src[pairs[:, 0]], dst[pairs[:, 1]], cfg.similarity)
    for gate in (2 * cfg.gate_m, cfg.gate_m, cfg.gate_m):
        pairs = _pairs(src_tree, src, dst, tree, tf, gate)
        if len(pairs) < 3:
            break
        tf = fit_similarity(src[pairs[:, 0]], dst[pairs[:, 1]], cfg.similarity)
    d, _ = tree.query(tf.apply(src), distance_upper_bound=cfg.gate_m)
    ok = np.isfinite(d)
    rms = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("inf")
    return tf, int(ok.sum()), rms


def tf_inverse(tf: Similarity) -> Similarity:
    c, s = np.cos(-tf.angle) / tf.scale, np.sin(-tf.angle) / tf.scale
    t = -np.array([c * tf.t[0] - s * tf.t[1], s * tf.t[0] + c * tf.t[1]])
    return Similarity(1.0 / tf.scale, -tf.angle, (float(t[0]), float(t[1])))


def covered(points: np.ndarray, ref: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """Which ``points`` lie within the span of ``ref`` along its main axis (and near it across)."""
    if len(ref) < 2:
        return np.zeros(len(points), bool)
    mu = ref.mean(0)
    _, _, vt = np.linalg.svd(ref - mu, full_matrices=False)
    along, across = (ref - mu) @ vt[0], (ref - mu) @ vt[1]
    pa, pc = (points - mu) @ vt[0], (points - mu) @ vt[1]
    return (
        (pa >= along.min() - margin_m)
        & (pa <= along.max() + margin_m)
        & (pc >= across.min() - 0.1)
        & (pc <= across.max() + 0.1)
    )


def register(src: np.ndarray, dst: np.ndarray, cfg: RegistrationConfig | None = None) -> Registration:
    """The transform bringing plant positions ``src`` (N, 2) onto ``dst`` (M, 2), with its inliers."""
    cfg = cfg or RegistrationConfig()
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    if len(src) < 3 or len(dst) < 3:
        return Registration(IDENTITY, 0, min(len(src), len(dst)), float("inf"), 0)
    rng = np.random.Generator(np.random.PCG64(cfg.random_seed))
    tree = cKDTree(dst)
    k = min(cfg.neighbours, len(src) - 1)
    src_tree = cKDTree(src)
    _, nn = src_tree.query(src, min(6, len(src)))
    seeds = rng.choice(len(src), size=min(cfg.seeds, len(src)), replace=False)
    edges = np.array([(i, int(j)) for i in seeds for j in nn[i, 1 : k + 1]])
    # each hypothesis is scored where it was made, on the source plants near its seed: first on the
    # seed's nearest few (cheap), then on all near it after a local least-squares fit, at the tight gate
    scored: list[tuple[int, int, Similarity]] = []
    for seed, hyp in _edge_hypotheses(src, dst, edges, cfg):
        near = _count(tree, src[nn[seed]], hyp, 2 * cfg.gate_m)
        hyp = hyp[near >= len(nn[seed]) - 1]
        if len(hyp) == 0:
            continue
        local = src[src_tree.query_ball_point(src[seed], cfg.local_radius_m)]
        score = _count(tree, local, hyp, 2 * cfg.gate_m)
        for i in np.argsort(-score, kind="stable")[:3]:
            tf = Similarity(float(hyp[i, 0]), float(hyp[i, 1]), (float(hyp[i, 2]), float(hyp[i, 3])))
            d, j = tree.query(tf.apply(local), distance_upper_bound=2 * cfg.gate_m)
            ok = np.isfinite(d)
            if ok.sum() >= 3:
                tf = fit_similarity(local[ok], dst[j[ok]], cfg.similarity)
            d, _ = tree.query(tf.apply(local), distance_upper_bound=cfg.gate_m)
            scored.append((int(np.isfinite(d).sum()), seed, tf))
    if not scored:
        return Registration(IDENTITY, 0, min(len(src), len(dst)), float("inf"), 0)
    scored.sort(key=lambda r: r[0], reverse=True)
    results: list[tuple[int, float, Similarity]] = []
    for _score, _seed, tf0 in scored[: cfg.refine_top]:
        tf, n, rms = _refine(src, dst, tree, tf0, cfg)
        if abs(tf.scale - 1.0) <= cfg.max_scale_dev:
            results.append((n, -rms, tf))
    if not results:
        return Registration(IDENTITY, 0, min(len(src), len(dst)), float("inf"), 0)
    centre = src.mean(0)
    results.sort(key=lambda r: (r[0], r[1]), reverse=True)
    n, neg_rms, tf = results[0]
    best_centre = tf.apply(centre[None])[0]
    runner = max(
        (r[0] for r in results[1:] if np.hypot(*(r[2].apply(centre[None])[0] - best_centre)) > 3 * cfg.gate_m),
        default=0,
    )
    moved = tf.apply(src)
    overlap = max(n, min(int(covered(moved, dst).sum()), int(covered(dst, moved).sum())))
    return Registration(tf, n, overlap, -neg_rms, runner)
