"""The offline pass after the last frame: stitching, crop rows, and the final tables.

Replay is offline, so once every frame is tracked the tables in the (temporary) output folder are read
back and rewritten:

1. **Stitching** (:mod:`tracking.stitch`): online tracks that are one plant (close field positions, never
   in one frame, like sizes) get one final ``plant_id``; the online ID stays as ``track_id``.
2. **Crop rows** (:mod:`tracking.rows`), fitted on the final plants (each weighted by sightings x area):
   each is crop (``row``, ``row_offset_m``) or off-row vegetation; a plant on a row but far smaller than the
   row's plants (``rows.min_area_share`` of their median area) is not crop either (an in-row weed, or a
   fragment tracked beside its plant). A drive with no rows warns once and keeps everything crop.
3. ``plants.parquet``/``.csv`` hold the crop plants; ``weeds.parquet`` the off-row ones;
   ``observations.parquet`` and ``spray_log.parquet``/``.csv`` gain ``track_id`` (and ``crop``). A spray
   whose final plant was already sprayed is a ``double_spray`` (two tracks of one plant, each sprayed once).
4. ``summary.json`` gets the final counts (``outputs``) and a ``finalize`` section.

Field positions come from the tracker's field map (preset ``field``); without them (preset ``paper``) there is
nothing to stitch or fit: every track is a crop plant and the tables keep the online IDs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from replay.sinks._files import write_json, write_table
from replay.sinks.plants import PlantTableConfig, plant_table, with_sprays
from tracking.errors import Warnings
from tracking.rows import RowConfig, fit_rows, label_rows, undersized
from tracking.stitch import StitchConfig, stitch, track_summary

WEED_COLUMNS = ("weed_id", "along_m", "across_m", "area_cm2", "area_px", "first_frame", "last_frame", "n_obs")


@dataclass(frozen=True)
class FinalizeConfig:
    """``[finalize]`` in a replay config: the offline pass after the last frame."""

    enabled: bool = True
    stitch: bool = True
    rows: RowConfig = field(default_factory=RowConfig)
    stitching: StitchConfig = field(default_factory=StitchConfig)


def stitched_observations(obs: pl.DataFrame, cfg: FinalizeConfig, gsd_mm: float) -> tuple[pl.DataFrame, int]:
    """Observations with ``track_id`` (online) and ``plant_id`` (final); and how many tracks were merged away."""
    obs = obs.rename({"plant_id": "track_id"})
    if not cfg.stitch or obs.is_empty() or obs["along_m"].null_count() == len(obs):
        return obs.with_columns(pl.col("track_id").alias("plant_id")), 0
    cm2 = (gsd_mm / 10.0) ** 2  # the field map's metres use this ground sampling, so must its areas
    area = obs.select(pl.when(pl.col("complete")).then(pl.col("area_px") * cm2)).to_series().to_numpy()
    along, across = (obs[c].fill_null(np.nan).to_numpy() for c in ("along_m", "across_m"))
    ts = track_summary(obs["track_id"].to_numpy(), obs["frame"].to_numpy(), along, across, np.asarray(area, np.float64))
    mapping = stitch(ts, cfg.stitching)
    keys = pl.DataFrame({"track_id": list(mapping), "plant_id": list(mapping.values())},
                        schema={"track_id": pl.Int64, "plant_id": pl.Int64})  # fmt: skip
    out = obs.join(keys, on="track_id", how="left")
    merged = len(mapping) - len(set(mapping.values()))
    return out, merged


def _row_weight(n_obs: np.ndarray, area: np.ndarray) -> np.ndarray:
    """A plant's weight in the row fit: sightings x area (an unknown area counts as the median known one), so
    many small weeds, or the neighbouring beds' plants at the lateral edges, do not outweigh the crop rows."""
    area = np.asarray(area, np.float64)
    known = np.isfinite(area) & (area > 0)
    fill = float(np.median(area[known])) if known.any() else 1.0
    return np.asarray(n_obs, np.float64) * np.where(known, area, fill)


def _weeds(table: pl.DataFrame, obs: pl.DataFrame) -> pl.DataFrame:
    """``weeds.parquet`` rows from off-row plants; areas over all sightings where none was complete."""
    any_area = obs.group_by("plant_id").agg(
        pl.col("area_px").median().alias("_apx"), pl.col("area_cm2").median().alias("_acm2")
    )
    return (
        table.join(any_area, on="plant_id", how="left")
        .with_columns(pl.col("area_px").fill_null(pl.col("_apx")), pl.col("area_cm2").fill_null(pl.col("_acm2")))
        .rename({"plant_id": "weed_id"})
        .select(*WEED_COLUMNS, "track_ids")
    )


def _sprays(sprays: pl.DataFrame, obs: pl.DataFrame, crop_ids: set[int]) -> pl.DataFrame:
    """The spray log with ``track_id``, the final ``plant_id``, ``crop`` and ``double_spray``."""
    keys = obs.select("track_id", "plant_id").unique()
    out = sprays.rename({"plant_id": "track_id"}).join(keys, on="track_id", how="left")
    out = out.with_columns(pl.col("plant_id").fill_null(pl.col("track_id"))).sort("frame", "t_ns")
    out = out.with_columns(
        pl.col("plant_id").is_in(list(crop_ids)).alias("crop"),
        (pl.col("plant_id").cum_count().over("plant_id") > 1).alias("double_spray"),
    )
    lead = ["frame", "t_ns", "plant_id", "track_id"]
    return out.select(*lead, *(c for c in out.columns if c not in lead))


def finalize_outputs(
    outdir: Path,
    summary: dict[str, Any] | None,
    cfg: FinalizeConfig,
    gsd_mm: float | None,
    field_gsd_mm: float,
    plants_cfg: PlantTableConfig | None = None,
    warnings: Warnings | None = None,
) -> dict[str, Any] | None:
    """Rewrite the tables in ``outdir`` (see the module doc); returns the updated summary document.

    ``gsd_mm``: the drive's ground sampling (None: unknown, areas in pixels); ``field_gsd_mm``: the one
    the tracker's field positions were computed with.
    """
    if not cfg.enabled:
        return summary
    warnings = warnings if warnings is not None else Warnings()
    obs0 = pl.read_parquet(outdir / "observations.parquet")
    sprays0 = pl.read_parquet(outdir / "spray_log.parquet")
    obs, merged = stitched_observations(obs0, cfg, field_gsd_mm)
    table = plant_table(obs, plants_cfg or PlantTableConfig(), gsd_mm)
    tracks = obs.group_by("plant_id").agg(pl.col("track_id").unique().sort().alias("_t"))
    table = table.join(tracks, on="plant_id", how="left").with_columns(
        pl.col("_t").list.len().cast(pl.Int64).alias("n_tracks"),
        pl.col("_t").cast(pl.List(pl.String)).list.join(";").alias("track_ids"),
    ).drop("_t")  # fmt: skip
    along = table["along_m"].fill_null(np.nan).to_numpy()
    across = table["across_m"].fill_null(np.nan).to_numpy()
    fit_on = table["n_obs"].to_numpy() >= cfg.rows.min_sightings
    weight = _row_weight(table["n_obs"].to_numpy(), table["area_px"].fill_null(np.nan).to_numpy())
    fit = fit_rows(along[fit_on], across[fit_on], weight[fit_on], cfg.rows)
    if not fit.found:
        name = outdir.name.split(".tmp-")[0]  # the output's own name, not its temporary sibling's
        warnings.warn("no_rows", f"{name}: no crop rows found ({fit.reason}): every plant counts as crop")
    lab = label_rows(fit, along, across, cfg.rows)
    table = table.with_columns(pl.Series("row", lab.row, pl.Int64))  # -1: off-row, or no rows found
    table = table.with_columns(pl.Series("row_offset_m", lab.row_offset_m, pl.Float64).fill_nan(None))
    small = undersized(table["area_px"].fill_null(np.nan).to_numpy(), lab.crop, cfg.rows.min_area_share)
    is_crop = pl.Series(lab.crop & ~small) if fit.found else pl.Series(lab.crop)
    crop = table.filter(is_crop)
    weeds = _weeds(table.filter(~is_crop), obs)
    crop_ids = set(crop["plant_id"].to_list())
    sprays = _sprays(sprays0, obs, crop_ids)
    cols = [c for c in crop.columns if c not in ("row_offset_m", "n_tracks", "track_ids", "quality")]
    at = cols.index("row") + 1
    cols[at:at] = ["row_offset_m"]
    plants = with_sprays(crop.select(*cols, "n_tracks", "track_ids", "quality"), sprays)
    obs = obs.with_columns(pl.col("plant_id").is_in(list(crop_ids)).alias("crop"))
    lead = ["frame", "t_ns", "plant_id", "track_id"]
    write_table(obs.select(*lead, *(c for c in obs.columns if c not in lead)), outdir / "observations.parquet")
    write_table(sprays, outdir / "spray_log.parquet", outdir / "spray_log.csv")
    write_table(plants, outdir / "plants.parquet", outdir / "plants.csv")
    write_table(weeds, outdir / "weeds.parquet")
    _rekey_thumbs(outdir / "thumbs.parquet", obs, crop_ids)
    info = {
        "tracks": int(obs0["plant_id"].n_unique()) if len(obs0) else 0,
        "tracks_merged": merged,
        "rows_found": fit.found,
        "rows": fit.n_rows,
        "row_slope": round(fit.slope, 5),
        "no_rows_reason": fit.reason or None,
        "crop_plants": len(plants),
        "weeds": len(weeds),
        "double_sprays": int(sprays["double_spray"].sum()),
        "sprays_off_row": int((~sprays["crop"]).sum()),
    }
    return _patch_summary(outdir / "summary.json", summary, info, plants, warnings)


def _rekey_thumbs(path: Path, obs: pl.DataFrame, crop_ids: set[int]) -> None:
    """The gallery's crops under the final IDs: a stitched plant keeps its first track's crop; weeds have none."""
    if not path.is_file():
        return
    ids = obs.select("track_id", "plant_id").unique()
    thumbs = pl.read_parquet(path).rename({"plant_id": "track_id"}).join(ids, on="track_id", how="inner")
    thumbs = thumbs.filter(pl.col("plant_id").is_in(list(crop_ids))).sort("plant_id", "track_id")
    thumbs = thumbs.unique("plant_id", keep="first", maintain_order=True)
    write_table(thumbs.select("plant_id", *(c for c in thumbs.columns if c != "plant_id")), path)


def _patch_summary(path: Path, doc: dict[str, Any] | None, info: dict[str, Any], plants: pl.DataFrame,
                   warnings: Warnings) -> dict[str, Any] | None:  # fmt: skip
    if doc is None and path.is_file():
        doc = json.loads(path.read_text(encoding="utf-8"))
    if doc is None:
        return None
    outputs = dict(doc.get("outputs", {}))
    outputs.update(plants=info["crop_plants"], plants_quality_ok=int((plants["quality"] == "ok").sum()),
                   weeds=info["weeds"], double_sprays=info["double_sprays"])  # fmt: skip
    doc = {**doc, "outputs": outputs, "finalize": info, "warnings": dict(warnings.counts)}
    write_json(path, doc)
    return doc
