"""``DIR/compare.rrd``: the common plant map on a ``date`` timeline, plants coloured by growth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import rerun as rr

from tracking.fieldmap import map_xy

APP_ID = "vegetrack-compare"
RGR_FULL = 0.3  # relative growth per day drawn fully green (0 and below: red)


def growth_colours(rgr: np.ndarray) -> np.ndarray:
    """(N, 3) uint8: red (no growth) to green (``RGR_FULL`` per day and more); grey where unknown."""
    x = np.clip(np.nan_to_num(rgr, nan=-1.0) / RGR_FULL, 0.0, 1.0)
    out = np.stack([220 * (1 - x), 60 + 160 * x, 60 * np.ones_like(x)], 1).astype(np.uint8)
    out[np.isnan(rgr)] = (160, 160, 160)
    return out


def write_rrd(growth: pl.DataFrame, path: Path) -> None:
    """One entity per status under ``field/``, logged at each pass's date; radius = the canopy's, if round."""
    rec = rr.RecordingStream(APP_ID)
    rec.save(path)
    try:
        for (date, run), rows in growth.sort("date", "run").group_by("date", "run", maintain_order=True):
            rec.set_time("date", timestamp=np.datetime64(date, "ns"))
            for status in ("present", "new", "missing"):
                sub = rows.filter(pl.col("status") == status)
                entity = f"field/{status}"
                if sub.height == 0:
                    rec.log(entity, rr.Clear(recursive=False))
                    continue
                xy = map_xy(sub.select("along_m", "across_m").to_numpy())
                area = sub["area_cm2"].fill_null(0.0).to_numpy()
                radii = np.maximum(np.sqrt(area / np.pi) / 100.0, 0.01)
                rgr = sub["rel_growth_per_day"].cast(pl.Float64).fill_null(np.nan).to_numpy()
                colours = growth_colours(rgr) if status != "missing" else np.full((sub.height, 3), 90, np.uint8)
                labels = [f"plant {k} ({run})" for k in sub["plant_key"].to_list()]
                rec.log(entity, rr.Points2D(xy, radii=radii, colors=colours, labels=labels))
        rec.flush()
    finally:
        rec.disconnect()
