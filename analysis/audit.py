"""The spray audit of a replay's outputs: was every plant sprayed exactly once?

Three views, each in ``audit.json`` (the ground-truth view in :mod:`analysis.audit_gt`):

- **by plant ID** (always): the spray log against the plant table.
- **ground truth** (``gt``: a simulated drive's folder or its ``gt.txt``): each spray event is matched to the
  ground-truth object whose mask, at the spray frame, covers the sprayed plant's centroid — or, failing that,
  has the largest IoU with the sprayed plant's mask in ``tracks.txt``. Objects are the crop plants (class 1)
  and, where the file has them, the weeds, volunteers and neighbouring beds' plants (class 2): a spray on a
  weed whose mask touches a crop plant hit the weed, not that plant (``sprays_hit_weed``). Events matching
  no crop plant "hit no plant" (``sprays_hit_no_plant``, those on weeds included). Ground-truth plants are
  the crop plants visible in the replayed frame range; the top-level counts are then theirs.
- **the sprayer's own commands** (a sprayer topic in the drive, ``/sprayer/events`` in simulated drives):
  commands are matched one-to-one to planned sprays (same or neighbouring nozzle, within ``tolerance_s``);
  a command left over within ``repeat_window_s`` of a planned spray, same nozzle and dose, is a repeated shot
  of it. They are then counted per planned plant and, with ground truth, per ground-truth plant (a command
  matching no planned spray is matched directly to a ground-truth plant crossing the nozzle line then).
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from analysis.audit_counts import LISTED, count_categories
from analysis.audit_gt import GroundTruthView, audit_ground_truth, gt_file, gt_line_events
from tracking.errors import InputError

if TYPE_CHECKING:
    from replay.records import SprayCommand


@dataclass(frozen=True)
class AuditConfig:
    tolerance_s: float = 0.15  # a sprayer command this close in time to a planned spray is that spray
    repeat_window_s: float = 0.5  # a further command this close to a planned spray is a repeated shot of it
    dose_scale: float = 0.15  # a dose differing by this fraction (from the typical ratio) costs like one tolerance
    unmatched_cost: float = 1.25  # cost of leaving a command or a planned spray unmatched (one tolerance = 1)

    def __post_init__(self) -> None:
        for key in ("tolerance_s", "repeat_window_s", "dose_scale", "unmatched_cost"):
            value = getattr(self, key)
            if not value > 0:
                raise ValueError(f"{key} must be > 0, got {value}")


def _read_parquet(path: Path) -> pl.DataFrame:
    try:
        return pl.read_parquet(path)
    except FileNotFoundError as e:
        raise InputError(f"{path}: missing; is {path.parent} a vegetrack replay output?") from e
    except (OSError, pl.exceptions.PolarsError) as e:
        raise InputError(f"{path}: unreadable table: {e}") from e


def load_outputs(outdir: Path) -> tuple[pl.DataFrame, pl.DataFrame, dict[str, Any]]:
    if not outdir.is_dir():
        raise InputError(f"{outdir}: no such replay output folder")
    plants = _read_parquet(outdir / "plants.parquet")
    sprays = _read_parquet(outdir / "spray_log.parquet")
    summary_path = outdir / "summary.json"
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except FileNotFoundError as e:
        raise InputError(f"{summary_path}: missing; is {outdir} a vegetrack replay output?") from e
    except (OSError, ValueError) as e:
        raise InputError(f"{summary_path}: unreadable: {e}") from e
    return plants, sprays, summary


def audit_by_plant(plants: pl.DataFrame, sprays: pl.DataFrame) -> dict[str, Any]:
    counts = dict(Counter(sprays["plant_id"].to_list()))
    known = set(plants["plant_id"].to_list())
    out = count_categories(counts, sorted(known))
    out["sprays_of_unknown_plants"] = sum(v for k, v in counts.items() if k not in known)
    return out


def audit_stitching(sprays: pl.DataFrame) -> dict[str, Any]:
    """Double sprays found by stitching (no ground truth needed): a spray on a track that stitching merged into
    a plant already sprayed, and sprays on off-row vegetation (not in ``plants.parquet``)."""
    doubles = sprays.filter(pl.col("double_spray"))
    tracks = sprays.filter(pl.col("plant_id").is_in(doubles["plant_id"].implode())).group_by("plant_id").agg(
        pl.col("track_id").sort()
    ).sort("plant_id")  # fmt: skip
    return {
        "double_sprays": len(doubles),
        "double_sprayed_plants": [
            {"plant_id": int(p), "track_ids": [int(t) for t in ts]} for p, ts in tracks.head(LISTED).iter_rows()
        ],
        "sprays_off_row": int((~sprays["crop"]).sum()) if "crop" in sprays.columns else 0,
    }


# -- the sprayer's own commands -------------------------------------------------------------------------


def match_commands(
    c_t: np.ndarray,
    c_noz: np.ndarray,
    c_dose: np.ndarray,
    ev_t: np.ndarray,
    ev_noz: np.ndarray,
    ev_dose: np.ndarray,
    cfg: AuditConfig,
) -> np.ndarray:
    """For each command, the index of the event it fired for, or -1.

    One-to-one first (optimal assignment on time difference, nozzle the same or a neighbour for a plant on
    a nozzle boundary, within ``tolerance_s``); then a command left over is a repeated shot of the nearest
    event within ``repeat_window_s`` on the same nozzle with the same dose (within ``dose_scale``).
    """
    from scipy.optimize import linear_sum_assignment

    tol = cfg.tolerance_s * 1e9
    match = np.full(len(c_t), -1, np.int64)
    if len(c_t) == 0 or len(ev_t) == 0:
        return match
    dt = np.abs(c_t[:, None] - ev_t[None, :])
    dn = np.abs(c_noz[:, None] - ev_noz[None, :])
    # The dose is a signature of the plant (∝ its area): |log| of the dose ratio, relative to the typical
    # ratio (the sprayer may use another ml/cm²), tells apart two plants sprayed at nearly the same time.
    with np.errstate(divide="ignore", invalid="ignore"):
        log_ratio = np.log(c_dose[:, None] / ev_dose[None, :])
    finite = np.isfinite(log_ratio)
    near = (dt <= tol) & (dn <= 1) & finite
    typical = np.median(log_ratio[near]) if near.any() else 0.0
    dose_cost = np.where(finite, np.abs(log_ratio - typical) / np.log1p(cfg.dose_scale), 0.0)
    allowed = (dt <= tol) & (dn <= 1)
    cost = np.where(allowed, dt / tol + 0.5 * (dn > 0) + dose_cost, 1e6)
    # Square problem with a "stay unmatched" option for every command and every event: a pair is matched
    # only if it costs less than leaving both unmatched (2 * unmatched_cost).
    nc, ne = cost.shape
    big = np.full((nc + ne, nc + ne), 1e6)
    big[:nc, :ne] = cost
    big[np.arange(nc), ne + np.arange(nc)] = cfg.unmatched_cost
    big[nc + np.arange(ne), np.arange(ne)] = cfg.unmatched_cost
    big[nc:, ne:] = 0.0
    rows, cols = linear_sum_assignment(big)
    ok = (rows < nc) & (cols < ne)
    rows, cols = rows[ok], cols[ok]
    ok = allowed[rows, cols]
    match[rows[ok]] = cols[ok]
    window = cfg.repeat_window_s * 1e9
    repeat = (dt <= window) & (dn == 0) & (dose_cost <= 1.0)  # a repeated shot: same nozzle, same dose
    for i in np.flatnonzero(match < 0):
        if repeat[i].any():
            match[i] = int(np.argmin(np.where(repeat[i], dt[i] / window + dose_cost[i], np.inf)))
    return match


def audit_sprayer(
    sprays: pl.DataFrame,
    commands: list[Any],
    plants: pl.DataFrame,
    cfg: AuditConfig,
    gtv: GroundTruthView | None = None,
    gt_line_events: tuple[list[int], np.ndarray, np.ndarray] | None = None,
) -> dict[str, Any]:
    """The sprayer's commands against the planned sprays (:func:`match_commands`), per planned spray and plant.

    With ground truth, commands are also counted per GT plant: through the planned spray they matched, or,
    for a command matching none, directly to a GT plant crossing the nozzle line (``gt_line_events``: GT
    IDs, crossing times, nozzles) that no matched command already covers.
    """
    ev_t = sprays["t_ns"].to_numpy().astype(np.float64)
    ev_noz = sprays["nozzle"].to_numpy()
    ev_pid = sprays["plant_id"].to_numpy()
    ev_dose = sprays["dose_ml"].to_numpy().astype(np.float64)
    c_t = np.asarray([c.t_ns for c in commands], np.float64)
    c_noz = np.asarray([c.nozzle for c in commands], np.int64)
    c_dose = np.asarray([c.dose_ml for c in commands], np.float64)
    match = match_commands(c_t, c_noz, c_dose, ev_t, ev_noz, ev_dose, cfg)
    matched = match >= 0
    per_event = np.bincount(match[matched], minlength=len(sprays))
    nozzle_mismatch = int((c_noz[matched] != ev_noz[match[matched]]).sum())
    dose = ev_dose[match[matched]]
    good = np.isfinite(dose) & (dose > 0)
    dose_ratio = (c_dose[matched][good] / dose[good]).tolist()
    by_plant: Counter[int] = Counter()
    for k, pid in enumerate(ev_pid.tolist()):
        by_plant[int(pid)] += int(per_event[k])
    out: dict[str, Any] = {
        "commands": len(commands),
        "commands_matching_a_planned_spray": int(per_event.sum()),
        "commands_matching_no_planned_spray": int((~matched).sum()),
        "planned_sprays_fired_once": int((per_event == 1).sum()),
        "planned_sprays_fired_more_than_once": int((per_event > 1).sum()),
        "planned_sprays_not_fired": int((per_event == 0).sum()),
        "plants_never_commanded": int(sum(1 for p in plants["plant_id"].to_list() if by_plant.get(int(p), 0) == 0)),
        "matched_on_a_neighbouring_nozzle": nozzle_mismatch,
        "median_dose_ratio": float(np.median(dose_ratio)) if dose_ratio else None,
        "tolerance_s": cfg.tolerance_s,
        "repeat_window_s": cfg.repeat_window_s,
    }
    if gtv is not None:
        gt_counts: Counter = Counter()
        for k, h in enumerate(gtv.hits):
            if h is not None:
                gt_counts[h] += int(per_event[k])
        direct = 0
        left = np.flatnonzero(~matched)
        if gt_line_events is not None and left.size:
            ids, g_t, g_noz = gt_line_events
            free = [k for k, g in enumerate(ids) if gt_counts.get(g, 0) == 0]
            m2 = match_commands(c_t[left], c_noz[left], c_dose[left], g_t[free], g_noz[free],
                                np.full(len(free), np.nan), cfg)  # fmt: skip
            for j in m2[m2 >= 0].tolist():
                gt_counts[ids[free[j]]] += 1
                direct += 1
        out["gt_commanded"] = count_categories(dict(gt_counts), gtv.universe)
        out["gt_commanded"]["commands_attributed_directly"] = direct
    return out


def _sprayer_commands(
    summary: dict[str, Any], topic: str | None, first_ns: int, last_ns: int, tol_ns: int
) -> tuple[list[SprayCommand] | None, str | None]:
    from replay.drive import open_drive
    from tracking.errors import Warnings

    path = (summary.get("input") or {}).get("path")
    if not path or not Path(path).exists():
        return None, f"the drive {path!r} named in summary.json is not there"
    drive = open_drive(path, Warnings(echo=False))
    sprayer = [t for t in drive.topics() if t.kind == "sprayer" and t.count]
    if topic is None and not sprayer:
        return None, "the drive recorded no sprayer commands"
    if topic is not None and topic not in {t.name for t in drive.topics()}:
        raise InputError(f"{path}: no topic {topic}; sprayer topics: {', '.join(t.name for t in sprayer) or 'none'}")
    cmds = [c for c in drive.sprays(topic) if first_ns - tol_ns <= c.t_ns <= last_ns + tol_ns]
    return cmds, None


def audit(
    outdir: str | Path, gt: str | Path | None = None, spray_topic: str | None = None, cfg: AuditConfig = AuditConfig()
) -> dict[str, Any]:
    """The audit of a replay output folder (see the module doc)."""
    outdir = Path(outdir)
    plants, sprays, summary = load_outputs(outdir)
    doc: dict[str, Any] = {
        "outdir": str(outdir.resolve()),
        "plants": len(plants),
        "sprays": len(sprays),
        "suspected_doubles": int(sprays["suspected_double"].sum()) if len(sprays) else 0,
        # crossings the spray stage's guard held (within a plant radius of a plant already sprayed)
        "sprays_suppressed": int(summary.get("outputs", {}).get("sprays_suppressed", 0)),
    }
    by_plant = audit_by_plant(plants, sprays)
    doc["by_plant_id"] = by_plant
    if "double_spray" in sprays.columns:  # the replay's offline stitching joined tracks into plants
        doc["stitching"] = audit_stitching(sprays)
    gtv = None
    top = by_plant
    if gt is not None:
        gtv = audit_ground_truth(sprays, summary, Path(gt), outdir / "tracks.txt")
        top = gtv.doc
        doc["ground_truth"] = {"path": str(gt_file(Path(gt)).resolve()), **top}
    for k in ("sprayed_exactly_once", "sprayed_more_than_once", "never_sprayed"):
        doc[k] = top[k]
    if gt is not None:
        doc["gt_plants"] = top["gt_plants"]
        doc["sprays_hit_no_plant"] = top["sprays_hit_no_plant"]
    frames = summary.get("frames", {})
    first_ns = (frames.get("first") or {}).get("t_ns", 0)
    last_ns = (frames.get("last") or {}).get("t_ns", 0)
    cmds, why = _sprayer_commands(summary, spray_topic, first_ns, last_ns, int(cfg.repeat_window_s * 1e9))
    if cmds is None:
        doc["sprayer"] = {"available": False, "reason": why}
    else:
        events = None
        if gtv is not None:
            events = gt_line_events(gtv, _read_parquet(outdir / "observations.parquet"), summary)
        doc["sprayer"] = {"available": True, **audit_sprayer(sprays, cmds, plants, cfg, gtv, events)}
    return doc


def format_audit(doc: dict[str, Any]) -> str:
    """The audit as a few human lines."""
    lines = [
        f"audit of {doc['outdir']}",
        f"  plants {doc['plants']}, sprays {doc['sprays']}, suspected doubles {doc['suspected_doubles']}, "
        f"held by the guard {doc.get('sprays_suppressed', 0)}",
    ]
    b = doc["by_plant_id"]
    lines.append(
        f"  by plant ID: exactly once {b['sprayed_exactly_once']}, more than once {b['sprayed_more_than_once']}, "
        f"never {b['never_sprayed']}"
    )
    if "stitching" in doc:
        st = doc["stitching"]
        ids = ", ".join(f"{d['plant_id']} (tracks {'+'.join(map(str, d['track_ids']))})"
                        for d in st["double_sprayed_plants"])  # fmt: skip
        lines.append(f"  after stitching: {st['double_sprays']} double sprays" + (f" on plants {ids}" if ids else "")
                     + f"; {st['sprays_off_row']} sprays on off-row vegetation")  # fmt: skip
    if "ground_truth" in doc:
        g = doc["ground_truth"]
        lines.append(
            f"  ground truth ({g['gt_plants']} plants): exactly once {g['sprayed_exactly_once']}, twice "
            f"{g['sprayed_twice']}, more than once {g['sprayed_more_than_once']}, never {g['never_sprayed']} "
            f"({g['never_sprayed_crossing_nozzle_line']} of them crossed the nozzle line); "
            f"sprays hitting no plant {g['sprays_hit_no_plant']} ({g.get('sprays_hit_weed', 0)} of them on weeds)"
        )
    s = doc["sprayer"]
    if not s["available"]:
        lines.append(f"  sprayer commands: none ({s['reason']})")
    else:
        lines.append(
            f"  sprayer commands {s['commands']}: {s['planned_sprays_fired_once']} planned sprays fired once, "
            f"{s['planned_sprays_fired_more_than_once']} more than once, {s['planned_sprays_not_fired']} not fired; "
            f"{s['commands_matching_no_planned_spray']} commands match no planned spray"
        )
        if "gt_commanded" in s:
            c = s["gt_commanded"]
            lines.append(
                f"  sprayer vs ground truth: exactly once {c['sprayed_exactly_once']}, more than once "
                f"{c['sprayed_more_than_once']}, never {c['never_sprayed']} ({c['commands_attributed_directly']} "
                "commands matched to a ground-truth plant directly)"
            )
    return "\n".join(lines)
