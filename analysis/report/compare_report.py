"""The report of a comparison across dates (a ``vegetrack compare`` output folder): growth curves with the
distribution per date, a map coloured by growth rate, missing and new plants, and the registration residuals."""

from __future__ import annotations

from typing import Any

import numpy as np
import plotly.graph_objects as go
import polars as pl

from analysis.report.inputs import CompareInputs
from analysis.report.page import Column, Page, cards, esc, fmt, table

STATUS_SYMBOL = {"present": "circle", "missing": "x-thin", "new": "diamond"}


def _num(s: pl.Series) -> np.ndarray:
    return s.cast(pl.Float64).fill_null(np.nan).to_numpy()


def position_shifts(growth: pl.DataFrame) -> pl.DataFrame:
    """For each plant found on two successive dates, how far its registered position moved (cm): what the
    registration left over, plus the plant's own change of centre as it grew."""
    g = growth.filter(pl.col("status") != "missing").sort("plant_key", "date", "run")
    g = g.with_columns(
        pl.col("along_m").shift(1).over("plant_key").alias("_a"),
        pl.col("across_m").shift(1).over("plant_key").alias("_c"),
    )
    g = g.filter(pl.col("_a").is_not_null() & pl.col("along_m").is_not_null())
    d = ((pl.col("along_m") - pl.col("_a")) ** 2 + (pl.col("across_m") - pl.col("_c")) ** 2).sqrt() * 100.0
    return g.select("plant_key", "date", "run", d.alias("shift_cm"))


def json_rows(obj: Any) -> tuple[list[str], list[dict[str, Any]]]:
    """A JSON value as table rows: a mapping of mappings (one row per key), a list of mappings, or key/value."""

    def flat(d: Any, prefix: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {}
        if isinstance(d, dict):
            for k, v in d.items():
                out.update(flat(v, f"{prefix}{k}."))
        elif isinstance(d, list) and all(isinstance(v, int | float) for v in d) and len(d) <= 9:
            out[prefix[:-1]] = ", ".join(fmt(float(v), 4) for v in d)
        else:
            out[prefix[:-1]] = d if isinstance(d, int | float | str | type(None)) else str(d)
        return out

    if isinstance(obj, dict) and obj and all(isinstance(v, dict) for v in obj.values()):
        rows = [{"name": k, **flat(v)} for k, v in obj.items()]
    elif isinstance(obj, list) and obj and all(isinstance(v, dict) for v in obj):
        rows = [flat(v) for v in obj]
    else:
        rows = [{"name": k, "value": v} for k, v in flat(obj).items()] if obj else []
    keys = list(dict.fromkeys(k for r in rows for k in r))
    return keys, rows


class CompareReport:
    def __init__(self, data: CompareInputs) -> None:
        self.d = data
        self.dates = sorted(set(data.growth["date"].to_list()))

    def page(self) -> Page:
        page = Page(f"vegetrack comparison report: {len(self.dates)} dates",
                    f"output folder {self.d.folder.name}")  # fmt: skip
        page.add("headline", "Headline", self.headline())
        page.add("growth", "Growth curves", self.curves(page))
        page.add("map", "Growth map", self.map(page))
        page.add("changes", "Missing and new plants", self.changes())
        page.add("registration", "Registration residuals", self.registration(page))
        return page

    def headline(self) -> str:
        g = self.d.growth
        counts = g.group_by("date", "status").len().sort("date", "status")
        per = {(d, s): n for d, s, n in counts.rows()}
        items: list[tuple[str, Any, str]] = [
            ("plants (keys)", g["plant_key"].n_unique(), ""),
            ("dates", len(self.dates), ""),
            ("passes", g["run"].n_unique(), ""),
        ]
        items += [(f"{s}, all dates", int(g.filter(pl.col("status") == s).height), "warn" if s != "present" else "")
                  for s in ("present", "missing", "new")]  # fmt: skip
        runs = g.group_by("date").agg(pl.col("run").unique().sort()).sort("date")
        status = ("present", "missing", "new")
        rows = [{"date": d, "runs": ", ".join(map(str, r)), **{s: per.get((d, s), 0) for s in status}}
                for d, r in runs.rows()]  # fmt: skip
        cols = [Column("date", "date", False), Column("runs", "passes", False), Column("present", "present"),
                Column("missing", "missing"), Column("new", "new")]  # fmt: skip
        ver = (self.d.summary.get("versions") or {}).get("vegetrack")
        return (
            cards(items)
            + table(cols, rows, "dates-table", sortable=False)
            + (f'<p class="note">vegetrack version {esc(ver)}</p>' if ver else "")
        )

    def curves(self, page: Page) -> str:
        g = self.d.growth.filter(pl.col("status") != "missing").sort("plant_key", "date")
        xs: list[Any] = []
        ys: list[Any] = []
        keys: list[Any] = []
        for key, sub in g.group_by("plant_key", maintain_order=True):
            xs += sub["date"].to_list() + [None]
            ys += sub["area_cm2"].to_list() + [None]
            keys += [key[0]] * len(sub) + [None]
        fig = go.Figure()
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=ys,
                mode="lines+markers",
                name="one line per plant",
                customdata=keys,
                line={"width": 1, "color": "rgba(46,139,62,0.35)"},
                marker={"size": 3},
                hovertemplate="plant %{customdata}<br>%{x}: %{y:.1f} cm²<extra></extra>",
            )
        )
        for d in self.dates:
            v = _num(g.filter(pl.col("date") == d)["area_cm2"])
            fig.add_trace(
                go.Box(
                    x=[d] * int(np.isfinite(v).sum()),
                    y=v[np.isfinite(v)],
                    name=f"{d} distribution",
                    boxpoints=False,
                    marker={"color": "#27432c"},
                    width=0.3,
                    showlegend=False,
                )
            )
        fig.update_layout(xaxis_title="date", yaxis_title="area (cm²)", xaxis={"type": "category"},
                          legend={"orientation": "h", "y": 1.1})  # fmt: skip
        return page.figure(fig, "fig-growth", height=460)

    def map(self, page: Page) -> str:
        g = self.d.growth
        per = g.group_by("plant_key").agg(
            pl.col("along_m").median(), pl.col("across_m").median(),
            pl.col("growth_cm2_per_day").mean().alias("rate"),
            pl.col("status").filter(pl.col("status") != "present").last().alias("change"),
        ).sort("plant_key")  # fmt: skip
        all_rates = _num(per["rate"])
        known = np.isfinite(all_rates).any()
        lo, hi = (float(np.nanmin(all_rates)), float(np.nanmax(all_rates))) if known else (0.0, 1.0)
        fig = go.Figure()
        for change in ("present", "new", "missing"):
            sel = (
                per.filter(pl.col("change").is_null())
                if change == "present"
                else per.filter(pl.col("change") == change)
            )
            if len(sel) == 0:
                continue
            rate = _num(sel["rate"])
            marker: dict[str, Any] = {"symbol": STATUS_SYMBOL[change], "size": 9 if change == "present" else 11}
            if change == "missing":
                marker["line"] = {"width": 2, "color": "#b3261e"}
            else:
                marker.update(color=np.nan_to_num(rate, nan=lo), colorscale="Viridis", cmin=lo, cmax=hi,
                              showscale=change == "present", colorbar={"title": "cm²/day"},
                              line={"width": 1 if change == "new" else 0, "color": "#1d2a1f"})  # fmt: skip
            fig.add_trace(go.Scatter(
                x=_num(sel["along_m"]), y=_num(sel["across_m"]), mode="markers", name=f"{change} ({len(sel)})",
                marker=marker,
                customdata=np.stack([sel["plant_key"].to_numpy().astype(object), rate.astype(object)], 1),
                hovertemplate="plant %{customdata[0]}<br>growth %{customdata[1]:.2f} cm²/day<extra></extra>",
            ))  # fmt: skip
        fig.update_layout(xaxis_title="along the row (m, first pass's frame)", yaxis_title="across (m)",
                          legend={"orientation": "h", "y": 1.12})  # fmt: skip
        return (
            '<p class="note">Colour: mean growth since the previous date (cm²/day) over the dates; crosses: '
            "plants missing on some date; diamonds: plants that appeared.</p>"
        ) + page.figure(fig, "fig-rate", 480)

    def changes(self) -> str:
        rows = self.d.growth.filter(pl.col("status") != "present").sort("status", "date", "plant_key").to_dicts()
        if not rows:
            return "<p>Every plant is present on every date.</p>"
        cols = [Column("status", "status", False), Column("date", "date", False), Column("plant_key", "plant", False),
                Column("run", "pass", False), Column("plant_id", "ID in that pass"),
                Column("along_m", "along_m", digits=3), Column("across_m", "across_m", digits=3),
                Column("area_cm2", "area (cm²)", digits=1)]  # fmt: skip
        return table(cols, rows, "changes-table")

    def registration(self, page: Page) -> str:
        out = []
        for name in ("transforms", "residuals"):
            keys, rows = json_rows(self.d.summary.get(name))
            if rows:
                numeric = {k: k != "name" and all(isinstance(r.get(k), int | float | None) for r in rows) for k in keys}
                cols = [Column(k, k, numeric[k], 4) for k in keys]
                out.append(f"<h3>{esc(name)} (summary.json)</h3>")
                out.append(table(cols, rows, f"{name}-table", sortable=False))
        if not out:
            out.append('<p class="note">summary.json holds no transforms or residuals.</p>')
        shifts = position_shifts(self.d.growth)
        out.append("<h3>Per-plant position shift after registration</h3>")
        if len(shifts) == 0:
            out.append('<p class="note">No plant was found on two dates.</p>')
            return "".join(out)
        fig = go.Figure()
        for d in self.dates[1:]:
            v = _num(shifts.filter(pl.col("date") == d)["shift_cm"])
            med = fmt(float(np.median(v)) if v.size else None)
            fig.add_trace(go.Histogram(x=v, name=f"{d} ({v.size} plants, median {med} cm)", opacity=0.7,
                                       xbins={"size": 0.25}))  # fmt: skip
        fig.update_layout(
            barmode="overlay",
            yaxis_title="plants",
            legend={"orientation": "h", "y": 1.12},
            xaxis_title="shift of a plant's registered position since its previous date (cm)",
        )
        out.append(page.figure(fig, "fig-residuals", 360))
        return "".join(out)
