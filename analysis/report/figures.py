"""The plotly figures of a pass report: field map, per-row distributions, area along each row, quality flags.

Pure functions from tables to ``go.Figure``; every trace is SVG (no WebGL), so a headless browser without a
GPU draws them too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import plotly.graph_objects as go
import polars as pl
from plotly.subplots import make_subplots

SPRAY_COLOURS = {"never sprayed": "#9aa09a", "sprayed once": "#2e8b3e", "sprayed twice": "#e08a00",
                 "sprayed 3+ times": "#b3261e"}  # fmt: skip
ROW_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")


@dataclass(frozen=True)
class Axes:
    """Where plants are drawn: field metres when the pass knew its motion, else image/frame proxies."""

    x: str
    y: str
    x_title: str
    y_title: str
    field: bool


def axes_for(plants: pl.DataFrame) -> Axes:
    if len(plants) and plants["along_m"].is_not_null().all() and plants["across_m"].is_not_null().all():
        return Axes("along_m", "across_m", "along the row (m)", "across (m)", True)
    return Axes("first_frame", "x_px", "frame of first sighting (no field positions)", "image x (px)", False)


def area_unit(plants: pl.DataFrame) -> tuple[str, str]:
    """The area column to show and its unit: cm² when the pass knew its ground sampling, else pixels."""
    if "area_cm2" in plants.columns and plants["area_cm2"].is_not_null().any():
        return "area_cm2", "cm²"
    return "area_px", "px"


def spray_status(sprays: pl.Series) -> list[str]:
    names = {0: "never sprayed", 1: "sprayed once", 2: "sprayed twice"}
    return [names.get(int(n), "sprayed 3+ times") for n in sprays.fill_null(0).to_list()]


def _num(s: pl.Series) -> np.ndarray:
    return s.cast(pl.Float64).fill_null(np.nan).to_numpy()


def field_map(plants: pl.DataFrame, weeds: pl.DataFrame | None, ax: Axes) -> go.Figure:
    """Plants at their positions, marker size by area, colour by spray status; rows as dashed lines; weeds."""
    col, unit = area_unit(plants)
    fig = go.Figure()
    area = _num(plants[col])
    top = np.nanmax(area) if np.isfinite(area).any() else 1.0
    biggest = float(np.clip(28.0 * np.sqrt(60.0 / max(len(plants), 1)), 10.0, 28.0))  # crowded maps: smaller
    size = 4 + (biggest - 4) * np.sqrt(np.nan_to_num(area, nan=0.0) / max(top, 1e-9))
    status = np.asarray(spray_status(plants["sprays"]))
    for r in sorted(set(plants["row"].to_list()) - {-1}):
        sel = plants.filter(pl.col("row") == r)
        xs, ys = _num(sel[ax.x]), _num(sel[ax.y])
        if np.isfinite(xs).any():
            y = float(np.nanmedian(ys))
            fig.add_trace(
                go.Scatter(
                    x=[np.nanmin(xs), np.nanmax(xs)],
                    y=[y, y],
                    mode="lines",
                    name=f"row {r}",
                    line={"dash": "dash", "width": 1, "color": "#8aa58f"},
                    hoverinfo="skip",
                )
            )
    hover = (
        "plant %{customdata[0]}<br>" + f"area %{{customdata[1]:.1f}} {unit}<br>"
        "ratio %{customdata[2]:.2f}<br>sprays %{customdata[3]}<br>row %{customdata[4]}<br>%{customdata[5]}"
        "<extra></extra>"
    )
    custom = np.stack([
        plants["plant_id"].to_numpy().astype(object), area.astype(object), _num(plants["ratio"]).astype(object),
        plants["sprays"].fill_null(0).to_numpy().astype(object), plants["row"].to_numpy().astype(object),
        plants["quality"].to_numpy().astype(object),
    ], axis=1) if len(plants) else np.zeros((0, 6), object)  # fmt: skip
    for name, colour in SPRAY_COLOURS.items():
        k = np.flatnonzero(status == name)
        if k.size == 0:
            continue
        fig.add_trace(go.Scatter(
            x=_num(plants[ax.x])[k], y=_num(plants[ax.y])[k], mode="markers", name=f"{name} ({k.size})",
            marker={"size": size[k], "color": colour, "line": {"width": 0.5, "color": "#1d2a1f"}, "opacity": 0.85},
            customdata=custom[k], hovertemplate=hover,
        ))  # fmt: skip
    if weeds is not None and len(weeds) and ax.field and {"along_m", "across_m"} <= set(weeds.columns):
        wa = _num(weeds["area_cm2"]) if "area_cm2" in weeds.columns else np.full(len(weeds), np.nan)
        wid = weeds["weed_id"].to_numpy() if "weed_id" in weeds.columns else np.arange(1, len(weeds) + 1)
        fig.add_trace(go.Scatter(
            x=_num(weeds["along_m"]), y=_num(weeds["across_m"]), mode="markers", name=f"weeds ({len(weeds)})",
            marker={"symbol": "x-thin", "size": 8, "line": {"width": 1.5, "color": "#7a3db8"}},
            customdata=np.stack([wid.astype(object), wa.astype(object)], axis=1),
            hovertemplate="weed %{customdata[0]}<br>area %{customdata[1]:.1f} cm²<extra></extra>",
        ))  # fmt: skip
    fig.update_layout(xaxis_title=ax.x_title, yaxis_title=ax.y_title, legend={"orientation": "h", "y": 1.12})
    return fig


def row_distributions(plants: pl.DataFrame) -> go.Figure:
    """Area, ellipse ratio and the first FD per crop row: one violin (with its box and points) per row."""
    col, unit = area_unit(plants)
    fd = "fd_1" if "fd_1" in plants.columns else None
    panels = [(col, f"area ({unit})"), ("ratio", "ellipse ratio R")] + ([(fd, "FD |Γ2|/|Γ1|")] if fd else [])
    fig = make_subplots(rows=1, cols=len(panels), subplot_titles=[t for _, t in panels])
    rows = sorted(set(plants["row"].to_list()))
    for j, (c, _) in enumerate(panels, start=1):
        for k, r in enumerate(rows):
            v = _num(plants.filter(pl.col("row") == r)[c])
            v = v[np.isfinite(v)]
            fig.add_trace(go.Violin(
                y=v, name="unknown" if r == -1 else f"row {r}", legendgroup=str(r), showlegend=j == 1,
                box_visible=True, points="all", pointpos=0, jitter=0.4, marker={"size": 3},
                line={"color": ROW_COLOURS[k % len(ROW_COLOURS)]},
            ), row=1, col=j)  # fmt: skip
    fig.update_layout(violinmode="overlay", legend={"orientation": "h", "y": -0.12})
    return fig


def rolling_median(x: np.ndarray, y: np.ndarray, window: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """``y`` sorted by ``x`` and smoothed by a centred running median of ``window`` points (ends shrink)."""
    ok = np.isfinite(x) & np.isfinite(y)
    order = np.argsort(x[ok], kind="stable")
    xs, ys = x[ok][order], y[ok][order]
    if xs.size == 0:
        return xs, ys
    half = window // 2
    pad = np.pad(ys, half, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1)
    return xs, np.median(win, axis=1)


def area_along_rows(plants: pl.DataFrame, ax: Axes) -> go.Figure:
    """Each plant's area against its position along the row, per row, with a running median: a wet patch or
    a failed sowing shows as a dip."""
    col, unit = area_unit(plants)
    fig = go.Figure()
    for k, r in enumerate(sorted(set(plants["row"].to_list()))):
        sel = plants.filter(pl.col("row") == r)
        x, y = _num(sel[ax.x]), _num(sel[col])
        name = "unknown" if r == -1 else f"row {r}"
        colour = ROW_COLOURS[k % len(ROW_COLOURS)]
        fig.add_trace(
            go.Scatter(
                x=x,
                y=y,
                mode="markers",
                name=name,
                legendgroup=name,
                customdata=sel["plant_id"],
                marker={"size": 5, "color": colour, "opacity": 0.55},
                hovertemplate="plant %{customdata}<br>%{y:.1f} " + unit + "<extra></extra>",
            )
        )
        xs, ys = rolling_median(x, y)
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=ys,
                mode="lines",
                name=f"{name} running median (7)",
                legendgroup=name,
                line={"color": colour, "width": 2},
                hoverinfo="skip",
            )
        )
    fig.update_layout(xaxis_title=ax.x_title, yaxis_title=f"area ({unit})", legend={"orientation": "h", "y": 1.15})
    return fig


def quality_flags(plants: pl.DataFrame) -> tuple[go.Figure, dict[str, int]]:
    """How many plants carry each quality flag (a plant may carry several)."""
    counts: dict[str, int] = {}
    for q in plants["quality"].fill_null("ok").to_list():
        for flag in q.split(";"):
            counts[flag] = counts.get(flag, 0) + 1
    names = sorted(counts, key=lambda f: (f != "ok", f))
    fig = go.Figure(
        go.Bar(
            x=names,
            y=[counts[n] for n in names],
            text=[counts[n] for n in names],
            marker={"color": ["#2e8b3e" if n == "ok" else "#e08a00" for n in names]},
        )
    )
    fig.update_layout(yaxis_title="plants", xaxis_title="quality flag")
    return fig, counts
