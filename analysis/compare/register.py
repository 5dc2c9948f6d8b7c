"""Robust registration of two plant maps: RANSAC on plant constellations, then least squares.

Rows look periodic along their length, so a hypothesis is scored by how many plants land within a
tight gate of a plant of the other map (after refinement), not by nearest-neighbour distances: a shift
by one plant spacing keeps the rows on top of each other but breaks the irregular parts (gaps, dead
plants, uneven spacing, row ends), and so loses inliers.

Whether two maps are of one field rests on how far the inliers lie beyond chance, not on their share of
everything seen (a weedy or noisy pass has many plants the other lacks). Agreement is scored by a
kernel, ``sum(1 - (d / gate)**2)`` over the inliers (a true match puts them close, a chance one anywhere
within the gate); chance is the best score of any other offset along the rows: the transform found,
shifted along the main axis by more than a plant's size, refined as the transform was. :func:`verdict`
accepts a registration with at least ``min_inliers`` whose ``lift`` (score over chance) is ``min_lift``,
or, where nearly all plants of the overlap agree (``full_share``; a short pass of regular rows), whose
lift is at least ``full_lift``.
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
    min_lift: float = 1.5  # score / chance (the best score of any other offset along the rows)
    full_share: float = 0.9  # inliers / plants where both passes looked, for ...
    full_lift: float = 1.2  # ... the lift that then suffices
    chance_reach_m: float = 1.0  # offsets along the rows tried for the chance level: up to this far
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
    score: float = 0.0  # kernel score of the inliers (see the module's doc)
    chance: int = 0  # the most inliers at another offset along the rows
    chance_score: float = 0.0  # the best score there

    @property
    def inlier_share(self) -> float:
        return min(self.inliers / max(self.overlap, 1), 1.0)

    @property
    def lift(self) -> float:
        """The score over chance (at least 1)."""
        return self.score / max(self.chance_score, 1.0)

    def as_dict(self) -> dict[str, object]:
        return {
            "inliers": self.inliers,
            "overlap": self.overlap,
            "inlier_share": self.inlier_share,
            "residual_m": self.residual_m,
            "runner_up_inliers": self.runner_up,
            "score": self.score,
            "chance_inliers": self.chance,
            "chance_score": self.chance_score,
            "lift": self.lift,
        }


def verdict(r: Registration, cfg: RegistrationConfig) -> str | None:
    """None if ``r`` is a match far beyond chance, else why not (one clause, with the overlap)."""
    full = r.inlier_share >= cfg.full_share and r.lift >= cfg.full_lift
    if r.inliers >= cfg.min_inliers and (r.lift >= cfg.min_lift or full):
        return None
    return (
        f"{r.inliers} of {r.overlap} plants where both passes looked agree within {cfg.gate_m * 100:g} cm "
        f"({r.inlier_share:.0%}), {r.chance} at another offset along the rows (score {r.score:.1f} vs "
        f"{r.chance_score:.1f}: {r.lift:.2f}x; need {cfg.min_inliers} plants and {cfg.min_lift:g}x, "
        f"or {cfg.full_lift:g}x where {cfg.full_share:.0%} agree)"
    )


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


def main_axis(points: np.ndarray) -> np.ndarray:
    """Unit vector of the points' main axis (along the rows)."""
    if len(points) < 2:
        return np.array([1.0, 0.0])
    _, _, vt = np.linalg.svd(points - points.mean(0), full_matrices=False)
    return vt[0]


def _agreement(tree: cKDTree, pts: np.ndarray, gate: float) -> tuple[int, float]:
    """Inliers of ``pts`` within ``gate`` of the tree's points, and their kernel score."""
    d, _ = tree.query(pts, distance_upper_bound=gate)
    d = d[np.isfinite(d)]
    return len(d), float(np.sum(1.0 - (d / gate) ** 2))


def _chance(
    src: np.ndarray, dst: np.ndarray, tree: cKDTree, tf: Similarity, cfg: RegistrationConfig
) -> tuple[int, float]:
    """The most inliers and the best score of ``tf`` shifted along the rows by more than a plant's size:
    every shift scored at once, the best few then refined at the tight gate (a few least-squares steps)."""
    axis = main_axis(dst)
    step = cfg.gate_m / 2
    d = np.arange(-cfg.chance_reach_m, cfg.chance_reach_m + step / 2, step)
    d = d[np.abs(d) >= 4 * cfg.gate_m]
    moved = tf.apply(src)
    dist, _ = tree.query((moved[None] + d[:, None, None] * axis).reshape(-1, 2), distance_upper_bound=cfg.gate_m)
    dist = dist.reshape(len(d), len(src))
    hit = np.isfinite(dist)
    scores = np.where(hit, 1.0 - (np.where(hit, dist, 0.0) / cfg.gate_m) ** 2, 0.0).sum(1)
    best, best_score = int(hit.sum(1).max(initial=0)), float(scores.max(initial=0.0))
    src_tree = cKDTree(src)
    centre = moved.mean(0)
    for shift in d[np.argsort(-scores, kind="stable")[:8]]:
        t = Similarity(tf.scale, tf.angle, (tf.t[0] + shift * axis[0], tf.t[1] + shift * axis[1]))
        for _ in range(3):
            pairs = _pairs(src_tree, src, dst, tree, t, cfg.gate_m)
            if len(pairs) < 3:
                break
            t = fit_similarity(src[pairs[:, 0]], dst[pairs[:, 1]], cfg.similarity)
        if np.hypot(*(t.apply(src.mean(0)[None])[0] - centre)) < 3 * cfg.gate_m:
            continue  # refined back onto the transform found
        n, score = _agreement(tree, t.apply(src), cfg.gate_m)
        best, best_score = max(best, n), max(best_score, score)
    return best, best_score


def _candidates(
    src: np.ndarray, dst: np.ndarray, cfg: RegistrationConfig, rng: np.random.Generator
) -> list[Similarity]:
    """Hypotheses from constellations of ``src`` plants found in ``dst``, best first.

    Each is scored where it was made, on the source plants near its seed: first on the seed's nearest
    few (cheap), then on all near it after a local least-squares fit, at the tight gate.
    """
    tree = cKDTree(dst)
    k = min(cfg.neighbours, len(src) - 1)
    src_tree = cKDTree(src)
    _, nn = src_tree.query(src, min(6, len(src)))
    seeds = rng.choice(len(src), size=min(cfg.seeds, len(src)), replace=False)
    edges = np.array([(i, int(j)) for i in seeds for j in nn[i, 1 : k + 1]])
    scored: list[tuple[int, Similarity]] = []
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
            scored.append((int(np.isfinite(d).sum()), tf))
    scored.sort(key=lambda r: r[0], reverse=True)
    return [tf for _, tf in scored]


def register(src: np.ndarray, dst: np.ndarray, cfg: RegistrationConfig | None = None) -> Registration:
    """The transform bringing plant positions ``src`` (N, 2) onto ``dst`` (M, 2), with its inliers.

    Constellations are seeded in ``src`` first; if the best is no match beyond chance, also in ``dst``:
    a weedy map's seeds and their neighbours are mostly weeds, which the other map lacks, while the
    clean map's crop constellations are all in the weedy one.
    """
    cfg = cfg or RegistrationConfig()
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    none = Registration(IDENTITY, 0, min(len(src), len(dst)), float("inf"), 0)
    if len(src) < 3 or len(dst) < 3:
        return none
    rng = np.random.Generator(np.random.PCG64(cfg.random_seed))
    tree = cKDTree(dst)
    results = _refined(src, dst, tree, _candidates(src, dst, cfg, rng)[: cfg.refine_top], cfg)
    best = _registration(src, dst, tree, results, cfg) if results else none
    if verdict(best, cfg) is not None:
        back = [tf_inverse(tf) for tf in _candidates(dst, src, cfg, rng)[: cfg.refine_top]]
        results += _refined(src, dst, tree, back, cfg)
        best = _registration(src, dst, tree, results, cfg) if results else none
    return best


Refined = tuple[float, int, float, Similarity]  # score, inliers, RMS distance of the inliers, transform


def _refined(
    src: np.ndarray, dst: np.ndarray, tree: cKDTree, starts: list[Similarity], cfg: RegistrationConfig
) -> list[Refined]:
    out = []
    for tf0 in starts:
        tf, n, rms = _refine(src, dst, tree, tf0, cfg)
        if abs(tf.scale - 1.0) <= cfg.max_scale_dev:
            out.append((_agreement(tree, tf.apply(src), cfg.gate_m)[1], n, rms, tf))
    return out


def _registration(
    src: np.ndarray, dst: np.ndarray, tree: cKDTree, results: list[Refined], cfg: RegistrationConfig
) -> Registration:
    """The best refined hypothesis, by score (a periodic alias may have as many inliers, not as close)."""
    results = sorted(results, key=lambda r: (r[0], -r[2]), reverse=True)
    score, n, rms, tf = results[0]
    centre = src.mean(0)
    best_centre = tf.apply(centre[None])[0]
    runner = max(
        (r[1] for r in results[1:] if np.hypot(*(r[3].apply(centre[None])[0] - best_centre)) > 3 * cfg.gate_m),
        default=0,
    )
    moved = tf.apply(src)
    overlap = max(n, min(int(covered(moved, dst).sum()), int(covered(dst, moved).sum())))
    chance, chance_score = _chance(src, dst, tree, tf, cfg)
    return Registration(tf, n, overlap, rms, runner, score, chance, chance_score)
