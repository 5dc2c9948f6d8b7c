"""The offline pass after the last frame: stitching, crop rows, and the final tables.

Replay is offline, so once every frame is tracked the tables in the (temporary) output folder are read
back and rewritten (``observations.parquet`` in parts of whole tracks or plants, :mod:`replay.sinks.partitions`,
and row group by row group, so a long drive's observations are never held whole):

1. **Stitching** (:mod:`tracking.stitch`): online tracks that are one plant (close field positions, never
   in one frame, like sizes; or a fragment tracked beside its plant) get one final ``plant_id``; the online
   ID stays as ``track_id``. The plant table counts one sighting per frame (the areas of co-visible tracks
   of one plant summed).
2. **Crop rows** (:mod:`tracking.rows`), fitted on the final plants with what the camera saw of each
   (:func:`row_cues`: at the lateral image edge, where in the image, how big): each is crop (``row``,
   ``row_offset_m``: within the row tolerance, widened for a blob bigger than the median crop plant by the
   shift its extra area could give its centroid, ``rows.merged_slack``) or off-row vegetation; a plant on a
   row but far smaller than the row's plants (``rows.min_area_share`` of their median area), or at one place
   of its row with a bigger plant (:mod:`tracking.rowplants`), is not crop either (an in-row weed, or a
   fragment tracked beside its plant). A drive with no rows warns once and keeps everything crop.
3. ``plants.parquet``/``.csv`` hold the crop plants; ``weeds.parquet`` the off-row ones;
   ``observations.parquet`` and ``spray_log.parquet``/``.csv`` gain ``track_id`` (and ``crop``). A spray
   whose final plant was already sprayed is a ``double_spray`` (two tracks of one plant, each sprayed once).
4. ``summary.json`` gets the final counts (``outputs``) and a ``finalize`` section.

The plant table is computed here only (``plants.parquet``: no sink keeps observations for it), with the
offline pass off too (``enabled = false``: the online IDs, ``row`` from lateral gaps).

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
import pyarrow.parquet as pq

from replay.allocator import release_memory
from replay.sinks._files import write_json, write_table
from replay.sinks.partitions import PARTITION_ROWS, frame_parts, groups, key_rows, part_labels, read_parts
from replay.sinks.plants import PlantTableConfig, plant_aggregates, plant_rows, plant_table_of_file, with_sprays
from replay.sinks.rowgroups import GROUP_ROWS, RowGroupWriter
from replay.sinks.thumbs import GROUP_ROWS as THUMB_ROWS
from tracking.errors import Warnings
from tracking.rowplants import crowded, merged_slack, small_at_taken_place
from tracking.rows import OFF_ROW, RowConfig, RowCues, fit_rows, label_rows
from tracking.stitch import StitchConfig, TrackSummary, beside_counts, stitch, sum_beside, track_summary, with_beside

WEED_COLUMNS = ("weed_id", "along_m", "across_m", "area_cm2", "area_px", "first_frame", "last_frame", "n_obs")


@dataclass(frozen=True)
class FinalizeConfig:
    """``[finalize]`` in a replay config: the offline pass after the last frame."""

    enabled: bool = True  # False: no stitching or rows; the plant table under the online IDs
    stitch: bool = True
    rows: RowConfig = field(default_factory=RowConfig)
    stitching: StitchConfig = field(default_factory=StitchConfig)


def stitched_observations(
    path: Path, cfg: FinalizeConfig, gsd_mm: float, max_rows: int = PARTITION_ROWS
) -> tuple[pl.DataFrame, int]:
    """``track_id`` (online) -> ``plant_id`` (final) for every track of an observation file (its ``plant_id``
    is the online ID); and how many tracks were merged away. Tracks are summarised in parts of whole tracks."""
    rows = key_rows(path, "plant_id")
    ids = rows["plant_id"].to_numpy()
    identity = pl.DataFrame({"track_id": ids, "plant_id": ids}, schema={"track_id": pl.Int64, "plant_id": pl.Int64})
    if not cfg.stitch or ids.size == 0:
        return identity, 0
    if not pl.scan_parquet(path).select(pl.col("along_m").is_not_null().any()).collect().item():
        return identity, 0
    cm2 = (gsd_mm / 10.0) ** 2  # the field map's metres use this ground sampling, so must its areas
    parts = groups(ids, part_labels(rows["rows"].to_numpy(), max_rows))
    cols = ("plant_id", "frame", "along_m", "across_m", "area_px", "complete")
    summaries = []
    radius = cfg.stitching.rider_max_m
    for obs in read_parts(path, "plant_id", parts, cols):
        area = obs.select(pl.when(pl.col("complete")).then(pl.col("area_px") * cm2)).to_series().to_numpy()
        along, across = (obs[c].fill_null(np.nan).to_numpy() for c in ("along_m", "across_m"))
        tid, frame = obs["plant_id"].to_numpy(), obs["frame"].to_numpy()
        summaries.append(track_summary(tid, frame, along, across, np.asarray(area, np.float64), radius))
    ts = _concat_summaries(summaries)
    if len(summaries) > 1 and cfg.stitching.riders:  # tracks seen beside each other: counted frame by frame
        ts = with_beside(ts, sum_beside([
            beside_counts(f["plant_id"].to_numpy(), f["frame"].to_numpy(),
                          f.select("along_m", "across_m").fill_null(np.nan).to_numpy(), radius)
            for f in frame_parts(path, ("plant_id", "along_m", "across_m"), max_rows)
        ]))  # fmt: skip
    mapping = stitch(ts, cfg.stitching)
    keys = pl.DataFrame({"track_id": list(mapping), "plant_id": list(mapping.values())},
                        schema={"track_id": pl.Int64, "plant_id": pl.Int64})  # fmt: skip
    merged = len(mapping) - len(set(mapping.values()))
    return keys, merged


def _concat_summaries(parts: list[TrackSummary]) -> TrackSummary:
    """One summary of parts over disjoint, increasing track ranges (as :func:`track_summary` of them all)."""
    if len(parts) == 1:
        return parts[0]
    return TrackSummary(
        np.concatenate([p.track_id for p in parts]),
        np.concatenate([p.xy for p in parts]),
        np.concatenate([p.area_cm2 for p in parts]),
        np.concatenate([p.n_obs for p in parts]),
        tuple(f for p in parts for f in p.frames),
    )


def row_cues(per_plant: pl.DataFrame, table: pl.DataFrame) -> RowCues:
    """Per plant of ``table``: share of its sightings at the lateral image edge (``_edge``), median lateral
    image position (``_lateral``, -1..1; NaN without the image width) from ``per_plant`` (one row a plant),
    and median area: the :class:`~tracking.rows.RowCues`."""
    cues = table.select("plant_id").join(per_plant, on="plant_id", how="left", maintain_order="left")
    edge, lateral = (cues[c].fill_null(np.nan).fill_nan(np.nan).to_numpy() for c in ("_edge", "_lateral"))
    return RowCues(edge, lateral, table["area_px"].fill_null(np.nan).to_numpy())


def one_row_per_frame(obs: pl.DataFrame) -> pl.DataFrame:
    """One sighting per (frame, plant): a plant stitched from co-visible tracks (a fragment riding beside it)
    keeps its largest track's row, with the areas of all of them summed."""
    if obs.is_empty() or not obs.select(pl.struct("frame", "plant_id").is_duplicated().any()).item():
        return obs
    areas = obs.group_by("frame", "plant_id").agg(
        pl.col("area_px").sum(),
        pl.when(pl.col("area_cm2").is_null().all()).then(None).otherwise(pl.col("area_cm2").sum()).alias("area_cm2"),
    )
    # stable sorts and order-keeping joins: polars promises no row order otherwise, not even run to run
    main = obs.sort("area_px", descending=True, maintain_order=True).unique(
        ["frame", "plant_id"], keep="first", maintain_order=True
    )
    joined = main.drop("area_px", "area_cm2").join(areas, on=["frame", "plant_id"], maintain_order="left")
    return joined.select(obs.columns).sort("frame", maintain_order=True)


def _plant_parts(
    path: Path, keys: pl.DataFrame, cfg: PlantTableConfig, gsd_mm: float | None, max_rows: int,
    image_width: int | None = None,
) -> tuple[pl.DataFrame, pl.DataFrame]:  # fmt: skip
    """The plant table of the final IDs, and per plant over all its sightings (the observation file read in
    parts of whole plants): median areas (``_apx``, ``_acm2``, for weeds), summed area (``_w``, the row fit's
    weight), and the row cues ``_edge``/``_lateral`` (:func:`row_cues`)."""
    half = (image_width - 1) / 2.0 if image_width else np.nan  # pixel-centre coordinates
    per_track = key_rows(path, "plant_id").rename({"plant_id": "track_id"}).join(keys, on="track_id")
    per_plant = per_track.group_by("plant_id").agg(pl.col("rows").sum()).sort("plant_id")
    label = pl.DataFrame({"plant_id": per_plant["plant_id"],
                          "_part": part_labels(per_plant["rows"].to_numpy(), max_rows)})  # fmt: skip
    tracks = per_track.join(label, on="plant_id")
    parts = groups(tracks["track_id"].to_numpy(), tracks["_part"].to_numpy())
    aggs, areas = [], []
    for part in read_parts(path, "plant_id", parts):
        obs = _final_ids(part, keys)
        aggs.append(plant_aggregates(one_row_per_frame(obs)))
        areas.append(obs.group_by("plant_id").agg(
            pl.col("area_px").median().alias("_apx"), pl.col("area_cm2").median().alias("_acm2"),
            pl.col("area_px").fill_null(0.0).sum().alias("_w"),
            pl.col("touches_edge").cast(pl.Float64).mean().alias("_edge"),
            ((pl.col("x_px") - half) / half).median().alias("_lateral"),
        ))  # fmt: skip
    return plant_rows(pl.concat(aggs), cfg, gsd_mm), pl.concat(areas)


def _final_ids(obs: pl.DataFrame, keys: pl.DataFrame) -> pl.DataFrame:
    """Observations as the sinks wrote them (online ``plant_id``) with ``track_id`` and the final ``plant_id``."""
    obs = obs.rename({"plant_id": "track_id"})
    final = pl.col("track_id").replace_strict(keys["track_id"], keys["plant_id"], return_dtype=pl.Int64)
    return obs.with_columns(final.alias("plant_id"))


def _weeds(table: pl.DataFrame, any_area: pl.DataFrame) -> pl.DataFrame:
    """``weeds.parquet`` rows from off-row plants; areas over all sightings (``any_area``: ``_apx``, ``_acm2``
    per plant) where none was complete."""
    return (
        table.join(any_area, on="plant_id", how="left", maintain_order="left")
        .with_columns(pl.col("area_px").fill_null(pl.col("_apx")), pl.col("area_cm2").fill_null(pl.col("_acm2")))
        .rename({"plant_id": "weed_id"})
        .select(*WEED_COLUMNS, "track_ids")
    )


def _sprays(sprays: pl.DataFrame, obs: pl.DataFrame, crop_ids: set[int]) -> pl.DataFrame:
    """The spray log with ``track_id``, the final ``plant_id``, ``crop`` and ``double_spray``."""
    keys = obs.select("track_id", "plant_id").unique()
    out = sprays.rename({"plant_id": "track_id"}).join(keys, on="track_id", how="left", maintain_order="left")
    out = out.with_columns(pl.col("plant_id").fill_null(pl.col("track_id"))).sort("frame", "t_ns", maintain_order=True)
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
    max_rows: int = PARTITION_ROWS,
    image_width: int | None = None,
) -> dict[str, Any] | None:
    """Rewrite the tables in ``outdir`` (see the module doc); returns the updated summary document.

    ``gsd_mm``: the drive's ground sampling (None: unknown, areas in pixels); ``field_gsd_mm``: the one
    the tracker's field positions were computed with; ``image_width`` (px) places each plant in the image
    for the crop rows (None: the rows are found without it). ``observations.parquet`` is never held whole: it
    is read in parts of whole tracks or plants of about ``max_rows`` rows, and rewritten row group by row group.
    """
    warnings = warnings if warnings is not None else Warnings()
    release_memory()  # what the drive freed (the sinks' buffers) back to the OS first
    obs_path = outdir / "observations.parquet"  # read in parts, never whole (replay.sinks.partitions)
    sprays0 = pl.read_parquet(outdir / "spray_log.parquet")
    plants_cfg = plants_cfg or PlantTableConfig()
    if not cfg.enabled:  # no offline pass: the plant table of the online IDs, nothing else rewritten
        plants = with_sprays(plant_table_of_file(obs_path, plants_cfg, gsd_mm, max_rows), sprays0)
        write_table(plants, outdir / "plants.parquet", outdir / "plants.csv")
        return _patch_summary(outdir / "summary.json", summary, None, plants, warnings)
    keys, merged = stitched_observations(obs_path, cfg, field_gsd_mm, max_rows)
    release_memory()  # each phase's scratch back to the OS before the next (peaks do not stack)
    table, per_plant = _plant_parts(obs_path, keys, plants_cfg, gsd_mm, max_rows, image_width)
    release_memory()
    tracks = keys.group_by("plant_id").agg(pl.col("track_id").unique().sort().alias("_t"))
    table = table.join(tracks, on="plant_id", how="left", maintain_order="left").with_columns(
        pl.col("_t").list.len().cast(pl.Int64).alias("n_tracks"),
        pl.col("_t").cast(pl.List(pl.String)).list.join(";").alias("track_ids"),
    ).drop("_t")  # fmt: skip
    along = table["along_m"].fill_null(np.nan).to_numpy()
    across = table["across_m"].fill_null(np.nan).to_numpy()
    # rows weigh the vegetation seen (area over all sightings of all tracks): a plant seen in one piece or two,
    # tracked as one track or as two, weighs the same
    joined = table.select("plant_id").join(per_plant.select("plant_id", "_w"), on="plant_id", how="left",
                                           maintain_order="left")  # fmt: skip
    weight = joined["_w"].fill_null(0.0).to_numpy()
    fit_on = table["n_obs"].to_numpy() >= cfg.rows.min_sightings
    cues = row_cues(per_plant, table).take(fit_on)
    fit = fit_rows(along[fit_on], across[fit_on], weight[fit_on], cfg.rows, cues)
    release_memory()
    if not fit.found:
        name = outdir.name.split(".tmp-")[0]  # the output's own name, not its temporary sibling's
        warnings.warn("no_rows", f"{name}: no crop rows found ({fit.reason}): every plant counts as crop")
    lab = label_rows(fit, along, across, cfg.rows)
    area_px, share, place = table["area_px"].fill_null(np.nan).to_numpy(), cfg.rows.same_place_share, cfg.rows.place_m
    slack = merged_slack(area_px, lab.crop, field_gsd_mm / 1000.0, cfg.rows.merged_slack)  # a weed in its blob
    lab = label_rows(fit, along, across, cfg.rows, slack) if slack.any() else lab
    table = table.with_columns(pl.Series("row", lab.row, pl.Int64))  # -1: off-row, or no rows found
    table = table.with_columns(pl.Series("row_offset_m", lab.row_offset_m, pl.Float64).fill_nan(None))
    small = small_at_taken_place(area_px, along, lab.row, lab.crop, cfg.rows.min_area_share, share, place)
    small |= crowded(along, np.where(lab.crop & ~small, lab.row, OFF_ROW), area_px, share, place, weight)
    is_crop = pl.Series(lab.crop & ~small) if fit.found else pl.Series(lab.crop)
    crop = table.filter(is_crop)
    weeds = _weeds(table.filter(~is_crop), per_plant)
    crop_ids = set(crop["plant_id"].to_list())
    sprays = _sprays(sprays0, keys, crop_ids)
    cols = [c for c in crop.columns if c not in ("row_offset_m", "n_tracks", "track_ids", "quality")]
    at = cols.index("row") + 1
    cols[at:at] = ["row_offset_m"]
    plants = with_sprays(crop.select(*cols, "n_tracks", "track_ids", "quality"), sprays)
    _rewrite_observations(obs_path, keys, crop_ids)
    release_memory()
    write_table(sprays, outdir / "spray_log.parquet", outdir / "spray_log.csv")
    write_table(plants, outdir / "plants.parquet", outdir / "plants.csv")
    write_table(weeds, outdir / "weeds.parquet")
    release_memory()
    _rekey_thumbs(outdir / "thumbs.parquet", keys, crop_ids)
    info = {
        "tracks": len(keys),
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


def _rewrite_observations(path: Path, keys: pl.DataFrame, crop_ids: set[int], group_rows: int = GROUP_ROWS) -> None:
    """``observations.parquet`` with ``track_id``, the final ``plant_id`` and ``crop``, row group by row group."""
    crop = pl.Series(sorted(crop_ids), dtype=pl.Int64)
    lead = ["frame", "t_ns", "plant_id", "track_id"]

    def final(df: pl.DataFrame) -> pl.DataFrame:
        df = _final_ids(df, keys).with_columns(pl.col("plant_id").is_in(crop.implode()).alias("crop"))
        return df.select(*lead, *(c for c in df.columns if c not in lead))

    out = RowGroupWriter(path, group_rows)
    try:
        src = pq.ParquetFile(path)
        for i in range(src.num_row_groups):  # the sink's groups, one at a time, in this thread (partitions.frame_parts)
            out.add(final(pl.DataFrame(pl.from_arrow(src.read_row_group(i, use_threads=False)))))
        empty = final(pl.DataFrame(pl.from_arrow(src.schema_arrow.empty_table())))
        src.close()
        out.commit(empty)
    except BaseException:
        out.abort()
        raise


def _rekey_thumbs(path: Path, keys: pl.DataFrame, crop_ids: set[int], part_rows: int = THUMB_ROWS) -> None:
    """The gallery's crops under the final IDs: a stitched plant keeps its first track's crop; weeds have none.
    ``keys``: the final IDs' keys (``track_id``, ``plant_id``). The crops kept are chosen on the IDs alone, then
    read and written ``part_rows`` plants at a time: the JPEGs are never held whole."""
    if not path.is_file():
        return
    crop = pl.Series(sorted(crop_ids), dtype=pl.Int64).implode()
    have = pl.read_parquet(path, columns=["plant_id"])["plant_id"].implode()
    first = (
        keys.filter(pl.col("track_id").is_in(have) & pl.col("plant_id").is_in(crop))
        .group_by("plant_id")
        .agg(pl.col("track_id").min())
        .sort("plant_id")
    )
    scan = pl.scan_parquet(path).rename({"plant_id": "track_id"})
    cols = ["plant_id", *scan.collect_schema().names()]
    out = RowGroupWriter(path, part_rows)
    try:
        for lo in range(0, len(first), part_rows):
            part = first.slice(lo, part_rows)
            t = part["track_id"]
            rows = scan.filter(pl.col("track_id").is_between(t.min(), t.max()) & pl.col("track_id").is_in(t.implode()))
            out.add(rows.collect().join(part, on="track_id").sort("plant_id").select(cols))
        out.commit(scan.head(0).collect().with_columns(pl.lit(None, pl.Int64).alias("plant_id")).select(cols))
    except BaseException:
        out.abort()
        raise


def _patch_summary(path: Path, doc: dict[str, Any] | None, info: dict[str, Any] | None, plants: pl.DataFrame,
                   warnings: Warnings) -> dict[str, Any] | None:  # fmt: skip
    """``summary.json`` with the plant counts in ``outputs`` (before ``observations``, where the plant sink's
    were) and, after the offline pass (``info``), its counts and section."""
    if doc is None and path.is_file():
        doc = json.loads(path.read_text(encoding="utf-8"))
    if doc is None:
        return None
    counts = {"plants": len(plants), "plants_quality_ok": int((plants["quality"] == "ok").sum())}
    outputs: dict[str, Any] = {}
    for k, v in doc.get("outputs", {}).items():
        outputs.update(counts if k == "observations" else {})
        outputs[k] = v
    outputs.update(counts)
    if info is None:
        doc = {**doc, "outputs": outputs}
    else:
        outputs.update(weeds=info["weeds"], double_sprays=info["double_sprays"])
        doc = {**doc, "outputs": outputs, "finalize": info, "warnings": dict(warnings.counts)}
    write_json(path, doc)
    return doc
