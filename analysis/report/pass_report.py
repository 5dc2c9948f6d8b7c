"""The report of one pass (a ``vegetrack replay`` output folder): headline, field map, distributions, gallery,
audit problems with frame numbers, quality flags and a sortable plant table."""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from analysis.report import figures
from analysis.report.inputs import PassInputs
from analysis.report.page import Column, Page, cards, esc, fmt, jpeg_img, table


def nozzle_crossings(obs: pl.DataFrame, row_px: float | None) -> dict[int, int]:
    """Plant ID -> the first frame at which its centroid was past the nozzle row after a sighting before it
    (either direction), from the observations' image rows. The spray planner's field line sits at the same
    image row (its distance behind the camera is that row's), so this holds for both kinds of line."""
    if row_px is None or len(obs) == 0 or "y_px" not in obs.columns:
        return {}
    df = obs.select("plant_id", "frame", (pl.col("y_px") >= row_px).alias("past")).sort("plant_id", "frame")
    df = df.with_columns(pl.col("past").shift(1).over("plant_id").alias("before"))
    hit = df.filter(pl.col("before").is_not_null() & (pl.col("past") != pl.col("before")))
    first = hit.group_by("plant_id").agg(pl.col("frame").min()).sort("plant_id")
    return dict(zip(first["plant_id"].to_list(), first["frame"].to_list(), strict=True))


def _frames(values: list[int]) -> str:
    return ", ".join(str(v) for v in sorted(values))


class PassReport:
    def __init__(self, data: PassInputs) -> None:
        self.d = data
        s = data.summary
        self.row_px = ((s.get("outputs") or {}).get("spray_geometry") or {}).get("nozzle_row_px")
        self.crossed = nozzle_crossings(data.observations, self.row_px)
        self.ax = figures.axes_for(data.plants)
        self.area_col, self.unit = figures.area_unit(data.plants)

    def page(self) -> Page:
        s = self.d.summary
        inp = s.get("input") or {}
        title = f"vegetrack pass report: {inp.get('path', self.d.folder.name)}"
        sub = f"output folder {self.d.folder.name}"
        page = Page(title, sub)
        page.add("headline", "Headline", self.headline())
        page.add("map", "Field map", self.field_map(page))
        page.add("distributions", "Distributions per row", self.distributions(page))
        page.add("gallery", "Plants", self.gallery())
        page.add("problems", "Audit problems", self.problems())
        page.add("quality", "Quality flags", self.quality(page))
        page.add("plants", "Plant table", self.plant_table())
        return page

    # -- sections ---------------------------------------------------------------------------------------

    def headline(self) -> str:
        p, s, a = self.d.plants, self.d.summary, self.d.audit
        inp = s.get("input") or {}
        n = p["sprays"].fill_null(0)
        never = p.filter(n == 0)["plant_id"].to_list()
        never_crossed = sum(1 for pid in never if pid in self.crossed)
        doubles = int(self.d.sprays["suspected_double"].sum()) if len(self.d.sprays) else 0
        fr = s.get("frames") or {}
        weeds = len(self.d.weeds) if self.d.weeds is not None else None
        items: list[tuple[str, Any, str]] = [
            ("plants", len(p), ""),
            ("sprayed once", int((n == 1).sum()), ""),
            ("sprayed twice", int((n == 2).sum()), "bad" if (n == 2).any() else ""),
            ("sprayed 3+ times", int((n > 2).sum()), "bad" if (n > 2).any() else ""),
            ("never sprayed", len(never), ""),
            ("never sprayed, crossed the nozzle line", never_crossed, "bad" if never_crossed else ""),
            ("suspected doubles", doubles, "warn" if doubles else ""),
            ("sprays held by the guard", int((s.get("outputs") or {}).get("sprays_suppressed", 0)), ""),
            ("weeds", "n/a" if weeds is None else weeds, ""),
            ("frames read", fr.get("frames_read", fr.get("processed")), ""),
            ("frames damaged", fr.get("frames_damaged"), "warn" if fr.get("frames_damaged") else ""),
            ("frames skipped", fr.get("frames_skipped"), "warn" if fr.get("frames_skipped") else ""),
        ]
        out = [cards(items)]
        out.append(
            '<p class="note">Counts by plant ID from plants.parquet and spray_log.parquet. "Crossed the nozzle '
            f"line\": the plant's centroid passed image row {fmt(self.row_px, 1)} between two sightings."
            + ("" if weeds is not None else " Weeds: this pass has no weeds.parquet.")
            + "</p>"
        )
        gt = (a or {}).get("ground_truth")
        if gt:
            out.append("<h3>Against ground truth (audit.json)</h3>")
            out.append(cards([
                ("ground-truth plants", gt.get("gt_plants"), ""),
                ("sprayed exactly once", gt.get("sprayed_exactly_once"), ""),
                ("sprayed twice", gt.get("sprayed_twice"), "bad" if gt.get("sprayed_twice") else ""),
                ("sprayed more than once", gt.get("sprayed_more_than_once"),
                 "bad" if gt.get("sprayed_more_than_once") else ""),
                ("never sprayed", gt.get("never_sprayed"), ""),
                ("never sprayed, crossed the nozzle line", gt.get("never_sprayed_crossing_nozzle_line"),
                 "bad" if gt.get("never_sprayed_crossing_nozzle_line") else ""),
                ("sprays hitting no plant", gt.get("sprays_hit_no_plant"),
                 "warn" if gt.get("sprays_hit_no_plant") else ""),
            ]))  # fmt: skip
        elif a is None:
            out.append('<p class="note">No audit.json: run <code>vegetrack audit OUTDIR --gt SIMDIR</code> for '
                       "the ground-truth view.</p>")  # fmt: skip
        spr = (a or {}).get("sprayer") or {}
        if spr.get("available"):
            out.append("<h3>The sprayer's own commands (audit.json)</h3>")
            out.append(cards([
                ("sprayer commands", spr.get("commands"), ""),
                ("planned sprays fired once", spr.get("planned_sprays_fired_once"), ""),
                ("fired more than once", spr.get("planned_sprays_fired_more_than_once"),
                 "bad" if spr.get("planned_sprays_fired_more_than_once") else ""),
                ("not fired", spr.get("planned_sprays_not_fired"),
                 "bad" if spr.get("planned_sprays_not_fired") else ""),
                ("commands matching no planned spray", spr.get("commands_matching_no_planned_spray"),
                 "warn" if spr.get("commands_matching_no_planned_spray") else ""),
            ]))  # fmt: skip
        ver = s.get("versions") or {}
        rows = [
            ("drive", inp.get("path")), ("format / topic", f"{inp.get('format', '')} {inp.get('topic', '')}"),
            ("size", f"{inp.get('size_bytes', '')} bytes in {inp.get('files', '')} file(s)"),
            ("fingerprint", inp.get("fingerprint")), ("vegetrack version", ver.get("vegetrack")),
            ("tracker", (s.get("config") or {}).get("tracker_preset")), ("instances from", s.get("instances_from")),
            ("motion", s.get("motion_source")),
        ]  # fmt: skip
        out.append("<table>" + "".join(f'<tr><td class="s">{esc(k)}</td><td class="s">{esc(fmt(v))}</td></tr>'
                                        for k, v in rows) + "</table>")  # fmt: skip
        return "".join(out)

    def field_map(self, page: Page) -> str:
        fig = figures.field_map(self.d.plants, self.d.weeds, self.ax)
        note = (
            ""
            if self.ax.field
            else (
                '<p class="note">This pass has no field positions (motion unknown): '
                "plants are placed by the frame they were first seen and their image x.</p>"
            )
        )
        return note + page.figure(fig, "fig-map", height=520)

    def distributions(self, page: Page) -> str:
        a = page.figure(figures.row_distributions(self.d.plants), "fig-dist", height=420)
        b = page.figure(figures.area_along_rows(self.d.plants, self.ax), "fig-along", height=420)
        return a + "<h3>Area along each row</h3>" + b

    def gallery(self) -> str:
        t = self.d.thumbs
        if t is None or len(t) == 0:
            return '<p class="note">No thumbs.parquet in this folder (a replay from an older vegetrack).</p>'
        area = dict(zip(self.d.plants["plant_id"].to_list(), self.d.plants[self.area_col].to_list(), strict=True))
        frame = dict(zip(t["plant_id"].to_list(), t["frame"].to_list(), strict=True)) if "frame" in t.columns else {}
        parts = ['<p class="note">Each plant at its best complete sighting (nearest the image centre), outlined; '
                 "frame number in brackets.</p><div class=\"gallery\">"]  # fmt: skip
        for pid, data in zip(t["plant_id"].to_list(), t["jpeg"].to_list(), strict=True):
            a = area.get(pid)
            size = "never complete" if a is None else f"{fmt(a, 1)} {self.unit}"
            label = f"#{pid} · {size}" + (f" [{frame[pid]}]" if pid in frame else "")
            parts.append(f"<figure>{jpeg_img(data, f'plant {pid}')}<figcaption>{esc(label)}</figcaption></figure>")
        parts.append("</div>")
        return "".join(parts)

    def problem_rows(self) -> list[dict[str, Any]]:
        """Every double spray, suspected double and never-sprayed plant that crossed the nozzle line, with the
        frames to look at on the .rrd timeline."""
        sp, p = self.d.sprays, self.d.plants
        by_pid: dict[int, list[int]] = {}
        for pid, f in zip(sp["plant_id"].to_list(), sp["frame"].to_list(), strict=True):
            by_pid.setdefault(int(pid), []).append(int(f))
        rows: list[dict[str, Any]] = []
        for pid in sorted(k for k, v in by_pid.items() if len(v) > 1):
            rows.append({"problem": "sprayed more than once", "plant_id": pid, "frames": _frames(by_pid[pid]),
                         "detail": f"{len(by_pid[pid])} sprays"})  # fmt: skip
        if len(sp):
            for f, pid, other in sp.filter(pl.col("suspected_double")).select("frame", "plant_id", "double_of").rows():
                theirs = by_pid.get(int(other), []) if other is not None else []
                rows.append(
                    {
                        "problem": "suspected double",
                        "plant_id": int(pid),
                        "frames": str(f),
                        "detail": f"close to plant {other} sprayed at frame(s) {_frames(theirs) or '?'}",
                    }
                )
        never = p.filter(pl.col("sprays").fill_null(0) == 0)
        for pid, first, last in never.select("plant_id", "first_frame", "last_frame").rows():
            if pid in self.crossed:
                rows.append(
                    {
                        "problem": "missed: crossed the nozzle line unsprayed",
                        "plant_id": int(pid),
                        "frames": f"{first}–{last}",
                        "detail": f"crossed at frame {self.crossed[pid]}",
                    }
                )
        return rows

    def problems(self) -> str:
        rows = self.problem_rows()
        cols = [Column("problem", "problem", False), Column("plant_id", "plant"), Column("frames", "frames", False),
                Column("detail", "detail", False)]  # fmt: skip
        out = [table(cols, rows, "problems-table") if rows else "<p>No double sprays, suspected doubles or missed "
               "plants by plant ID.</p>"]  # fmt: skip
        left = int((self.d.plants["sprays"].fill_null(0) == 0).sum()) - sum(r["problem"].startswith("missed")
                                                                             for r in rows)  # fmt: skip
        out.append(
            f'<p class="note">{left} never-sprayed plant(s) did not reach the nozzle line in the replayed '
            "frames (not counted as problems). Frames are the image indices of the frame timeline in pass.rrd.</p>"
        )
        gt = (self.d.audit or {}).get("ground_truth")
        if gt:
            more, never = _id_list(gt, "sprayed_more_than_once_ids"), _id_list(gt, "never_sprayed_ids")
            out.append(
                "<h3>Ground truth (audit.json)</h3><p>Ground-truth plants sprayed more than once: "
                f"{more}; never sprayed: {never} "
                f"({esc(gt.get('never_sprayed_crossing_nozzle_line'))} of them crossed the nozzle line).</p>"
            )
        cmd = ((self.d.audit or {}).get("sprayer") or {}).get("gt_commanded")
        if cmd:
            more, never = _id_list(cmd, "sprayed_more_than_once_ids"), _id_list(cmd, "never_sprayed_ids")
            out.append(
                "<p>By the sprayer's own commands, ground-truth plants sprayed more than once: "
                f"{more}; never: {never}.</p>"
            )
        return "".join(out)

    def quality(self, page: Page) -> str:
        fig, counts = figures.quality_flags(self.d.plants)
        s = self.d.summary
        warn = s.get("warnings") or {}
        fr = s.get("frames") or {}
        reasons = fr.get("reasons") or {}
        items = [(f"warnings: {k}", v, "warn") for k, v in sorted(warn.items())]
        items += [(f"frames lost: {k}", v, "warn") for k, v in sorted(reasons.items())]
        items += [("messages recovered", fr.get("messages_recovered"), ""), ("chunks skipped", fr.get("chunks_skipped"),
                  "warn" if fr.get("chunks_skipped") else "")]  # fmt: skip
        return cards(items) + page.figure(fig, "fig-quality", height=300)

    def plant_table(self) -> str:
        p = self.d.plants
        keys = [
            "plant_id",
            "row",
            self.ax.x,
            self.ax.y,
            self.area_col,
            "ratio",
            "fd_1",
            "n_obs",
            "n_complete",
            "n_reidentified",
            "first_frame",
            "last_frame",
            "sprays",
            "spray_frame",
            "dose_ml",
            "quality",
        ]
        keys = list(dict.fromkeys(k for k in keys if k in p.columns))
        labels = {"plant_id": "plant", self.area_col: f"area ({self.unit})", "n_obs": "sightings",
                  "n_complete": "complete", "n_reidentified": "re-identified"}  # fmt: skip
        digits = {"along_m": 3, "across_m": 3, "ratio": 3, "fd_1": 3, "dose_ml": 3, self.area_col: 1}
        cols = [Column(k, labels.get(k, k), k != "quality", digits.get(k, 1)) for k in keys]
        rows = p.select(keys).to_dicts()
        for r in rows:
            for k in ("along_m", "across_m", "x_px"):
                if k in r and isinstance(r[k], float) and not np.isfinite(r[k]):
                    r[k] = None
        return table(cols, rows, "plant-table") + '<p class="note">Click a column header to sort.</p>'


def _id_list(section: dict[str, Any], key: str) -> str:
    """The IDs an audit section lists under ``key``, comma-separated and escaped ("none" if empty)."""
    return esc(", ".join(map(str, section.get(key) or [])) or "none")
