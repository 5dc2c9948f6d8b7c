"""One self-contained HTML page: plotly's JS once, inline CSS, figures with fixed div ids, sortable tables.

Why plotly: its figures are interactive (hover, zoom, legend toggles) with no server, and its whole JS bundle
can be inlined once (``plotly.offline.get_plotlyjs``), so a page opens offline from one file. Each figure is
written with ``include_plotlyjs=False`` and a fixed ``div_id`` (plotly picks random uuids otherwise), so the
same inputs give the same bytes.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib.metadata import version
from typing import Any

GENERATOR = "vegetrack report"

CSS = """
body{font:14px/1.45 system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;color:#1d2a1f;background:#f6f7f4}
header{background:#27432c;color:#fff;padding:14px 24px}
header h1{margin:0;font-size:22px} header p{margin:4px 0 0;opacity:.85;font-size:12px;word-break:break-all}
nav{position:sticky;top:0;background:#fff;border-bottom:1px solid #dde2d8;padding:6px 24px;z-index:5}
nav a{margin-right:14px;color:#27432c;text-decoration:none;font-weight:600}
main{padding:8px 24px 40px;max-width:1400px}
section{background:#fff;border:1px solid #dde2d8;border-radius:6px;margin:14px 0;padding:10px 16px}
h2{font-size:18px;margin:6px 0 10px;color:#27432c}
.cards{display:flex;flex-wrap:wrap;gap:10px}
.card{border:1px solid #dde2d8;border-radius:6px;padding:8px 12px;min-width:120px;background:#fbfcfa}
.card b{display:block;font-size:22px} .card span{font-size:12px;color:#56645a}
.card.bad b{color:#b3261e} .card.warn b{color:#9a6700}
.note{color:#56645a;font-size:12px}
table{border-collapse:collapse;font-size:12px;width:100%}
th,td{border-bottom:1px solid #e6e9e3;padding:3px 6px;text-align:right;white-space:nowrap}
th{background:#eef1ea;position:sticky;top:0;cursor:pointer;user-select:none}
th.asc::after{content:" \\25B2"} th.desc::after{content:" \\25BC"}
td.s,th.s{text-align:left}
.scroll{max-height:560px;overflow:auto}
.gallery{display:flex;flex-wrap:wrap;gap:6px}
.gallery figure{margin:0;width:132px;text-align:center;font-size:11px}
.gallery img{width:128px;height:128px;object-fit:contain;background:#222;border-radius:3px}
"""

SORT_JS = """
document.querySelectorAll('table.sortable').forEach(function (t) {
  var heads = t.tHead.rows[0].cells;
  Array.prototype.forEach.call(heads, function (th, i) {
    th.addEventListener('click', function () {
      var body = t.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      var num = th.getAttribute('data-type') === 'num', asc = !th.classList.contains('asc');
      Array.prototype.forEach.call(heads, function (h) { h.classList.remove('asc', 'desc'); });
      th.classList.add(asc ? 'asc' : 'desc');
      rows.sort(function (a, b) {
        var x = a.cells[i].getAttribute('data-v'), y = b.cells[i].getAttribute('data-v');
        if (x === '' || y === '') { return (x === '') - (y === ''); }
        var c = num ? Number(x) - Number(y) : (x < y ? -1 : x > y ? 1 : 0);
        return asc ? c : -c;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def esc(v: Any) -> str:
    return html.escape(str(v), quote=True)


def is_missing(v: Any) -> bool:
    return v is None or (isinstance(v, float) and not math.isfinite(v))


def fmt(v: Any, digits: int = 2) -> str:
    """A cell's text: '' for null/NaN, integers as they are, floats with ``digits`` decimals."""
    if is_missing(v):
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


@dataclass(frozen=True)
class Column:
    key: str
    label: str
    numeric: bool = True
    digits: int = 2


def table(columns: Sequence[Column], rows: Sequence[dict[str, Any]], table_id: str, sortable: bool = True) -> str:
    """An HTML table; numeric cells carry ``data-v`` so the plain-JS sort orders them as numbers."""
    cls = ' class="sortable"' if sortable else ""
    head = "".join(
        f'<th data-type="{"num" if c.numeric else "str"}"{"" if c.numeric else " class=s"}>{esc(c.label)}</th>'
        for c in columns
    )
    out = [f'<div class="scroll"><table id="{esc(table_id)}"{cls}><thead><tr>{head}</tr></thead><tbody>']
    for r in rows:
        cells = []
        for c in columns:
            v = r.get(c.key)
            numeric = c.numeric and isinstance(v, int | float)
            key = "" if v is None or is_missing(v) else (repr(float(v)) if numeric else str(v))
            s = "" if c.numeric else " class=s"
            cells.append(f'<td data-v="{esc(key)}"{s}>{esc(fmt(v, c.digits))}</td>')
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


def cards(items: Sequence[tuple[str, Any, str]]) -> str:
    """Headline numbers: (label, value, tone) with tone '', 'warn' or 'bad'."""
    parts = []
    for label, value, tone in items:
        cls = f"card {tone}".strip()
        parts.append(f'<div class="{cls}"><b>{esc(fmt(value))}</b><span>{esc(label)}</span></div>')
    return '<div class="cards">' + "".join(parts) + "</div>"


def jpeg_img(data: bytes, alt: str) -> str:
    return f'<img alt="{esc(alt)}" src="data:image/jpeg;base64,{base64.b64encode(data).decode("ascii")}">'


@dataclass
class Page:
    """Sections in order; :meth:`render` gives the whole document."""

    title: str
    subtitle: str
    sections: list[tuple[str, str, str]] = field(default_factory=list)
    plots: list[str] = field(default_factory=list)

    def add(self, section_id: str, heading: str, body: str) -> None:
        self.sections.append((section_id, heading, body))

    def figure(self, fig: Any, div_id: str, height: int | None = None) -> str:
        """A plotly figure as a ``<div>`` plus its script (plotly.js itself is inlined once by :meth:`render`)."""
        import plotly.io as pio

        if height is not None:
            fig.update_layout(height=height)
        fig.update_layout(margin={"l": 50, "r": 20, "t": 40, "b": 45}, template="plotly_white")
        self.plots.append(div_id)
        body = pio.to_html(
            fig,
            include_plotlyjs=False,
            full_html=False,
            div_id=div_id,
            config={"displaylogo": False, "responsive": True},
            validate=False,
        )
        return f'<div class="plot" data-plot="{esc(div_id)}">{body}</div>'

    def render(self) -> str:
        from plotly.offline import get_plotlyjs

        nav = "".join(f'<a href="#{esc(s)}">{esc(h)}</a>' for s, h, _ in self.sections)
        body = "".join(f'<section id="{esc(s)}"><h2>{esc(h)}</h2>{b}</section>' for s, h, b in self.sections)
        return (
            "<!DOCTYPE html>\n"
            '<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="generator" content="{GENERATOR} {esc(version("vegetrack"))}">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{esc(self.title)}</title><style>{CSS}</style>"
            f'<script type="text/javascript">{get_plotlyjs()}</script></head>\n'
            f"<body><header><h1>{esc(self.title)}</h1><p>{esc(self.subtitle)}</p></header>"
            f'<nav>{nav}</nav><main data-plots="{len(self.plots)}">{body}</main>'
            f"<script>{SORT_JS}</script></body></html>\n"
        )
