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
    max_scale_dev: float = 0.05  # |scale - 1| allowed
    seeds: int = 12  # source constellations tried
    subset: int = 150  # source plants scoring each hypothesis
    refine_top: int = 16  # best hypotheses refined by least squares
    min_inliers: int = 6
    min_share: float = 0.6  # inliers / plants of the overlap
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


def _hypotheses(src: np.ndarray, dst: np.ndarray, cfg: RegistrationConfig, rng: np.random.Generator) -> np.ndarray:
    """(H, 4) hypotheses scale, angle, tx, ty from matching short source edges to destination edges."""
    k = min(3, len(src) - 1)
    _, nn = cKDTree(src).query(src, k + 1)
    seeds = rng.choice(len(src), size=min(cfg.seeds, len(src)), replace=False)
    edges = np.array([(i, int(j)) for i in seeds for j in nn[i, 1:]])
    vb = src[edges[:, 1]] - src[edges[:, 0]]
    db = np.hypot(vb[:, 0], vb[:, 1])
    r_max = float(db.max() * (1 + cfg.max_scale_dev) + cfg.pair_tol_m)
    pairs = cKDTree(dst).query_pairs(r_max, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 4))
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
        out.append(np.column_stack([scale, angle, t]))
    return np.concatenate(out) if out else np.zeros((0, 4))


def _count(tree: cKDTree, pts: np.ndarray, h: np.ndarray, gate: float) -> np.ndarray:
    """Inliers of every hypothesis ``h`` (H, 4) for source points ``pts`` (S, 2)."""
    c, s = np.cos(h[:, 1]) * h[:, 0], np.sin(h[:, 1]) * h[:, 0]
    x = c[:, None] * pts[None, :, 0] - s[:, None] * pts[None, :, 1] + h[:, 2:3]
    y = s[:, None] * pts[None, :, 0] + c[:, None] * pts[None, :, 1] + h[:, 3:4]
    d, _ = tree.query(np.stack([x, y], -1).reshape(-1, 2), distance_upper_bound=gate)
    return np.isfinite(d).reshape(len(h), len(pts)).sum(1)


def _refine(src: np.ndarray, dst: np.ndarray, tree: cKDTree, tf: Similarity, cfg: RegistrationConfig):
    """Iterated least squares on mutual nearest neighbours within shrinking gates."""
    src_tree = cKDTree(src)
    pairs = np.zeros((0, 2), np.int64)
    for gate in (3 * cfg.gate_m, 2 * cfg.gate_m, cfg.gate_m, cfg.gate_m):
        moved = tf.apply(src)
        d, j = tree.query(moved, distance_upper_bound=gate)
        ok = np.isfinite(d)
        if ok.sum() < 3:
            break
        i = np.flatnonzero(ok)
        # mutual: the destination plant's nearest registered source plant is this one
        _, back = src_tree.query(tf_inverse(tf).apply(dst[j[i]]))
        i = i[back == i]
        if len(i) < 3:
            break
        pairs = np.stack([i, j[i]], 1)
        tf = fit_similarity(src[i], dst[j[i]], cfg.similarity)
    moved = tf.apply(src)
    d, _ = tree.query(moved, distance_upper_bound=cfg.gate_m)
    ok = np.isfinite(d)
    rms = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("inf")
    return tf, int(ok.sum()), rms, pairs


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
    hyp = _hypotheses(src, dst, cfg, rng)
    if len(hyp) == 0:
        return Registration(IDENTITY, 0, min(len(src), len(dst)), float("inf"), 0)
    sub = src[rng.choice(len(src), size=min(cfg.subset, len(src)), replace=False)]
    score = np.concatenate([_count(tree, sub, hyp[i : i + 2000], cfg.gate_m) for i in range(0, len(hyp), 2000)])
    order = np.argsort(-score, kind="stable")
    results = []
    centre = src.mean(0)
    for h in hyp[order[: cfg.refine_top * 4]]:
        tf0 = Similarity(float(h[0]), float(h[1]), (float(h[2]), float(h[3])))
        p0 = tf0.apply(centre[None])[0]
        if any(np.hypot(*(p0 - r[4])) < cfg.gate_m for r in results):
            continue  # the same alignment as one refined already
        tf, n, rms, _pairs = _refine(src, dst, tree, tf0, cfg)
        results.append((n, -rms, tf, _pairs, p0))
        if len(results) >= cfg.refine_top:
            break
    results.sort(key=lambda r: (r[0], r[1]), reverse=True)
    n, neg_rms, tf, _pairs, _ = results[0]
    best_centre = tf.apply(centre[None])[0]
    runner = max(
        (r[0] for r in results[1:] if np.hypot(*(r[2].apply(centre[None])[0] - best_centre)) > 3 * cfg.gate_m),
        default=0,
    )
    moved = tf.apply(src)
    overlap = min(int(covered(moved, dst).sum()), int(covered(dst, moved).sum()))
    return Registration(tf, n, overlap, -neg_rms, runner)
