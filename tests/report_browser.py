"""Load a report in Debian's headless Chromium over the DevTools protocol (playwright, no browser download),
with networking off, and say what rendered."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip

# For every plotly figure: its main SVG's size and how many drawn elements its data layers hold.
PLOTS_JS = """
() => Array.from(document.querySelectorAll('[data-plot]')).map(function (el) {
  var svg = el.querySelector('svg.main-svg');
  var box = svg ? svg.getBoundingClientRect() : {width: 0, height: 0};
  var drawn = Array.from(el.querySelectorAll('.trace path')).filter(function (p) {
    var d = p.getAttribute('d'); return d && d.length > 4 && d !== 'M0,0Z';
  }).length;
  return {id: el.getAttribute('data-plot'), svg: !!svg, width: box.width, height: box.height, drawn: drawn};
})
"""


def chromium_missing() -> str | None:
    """Why the browser tests cannot run here, or None."""
    if not Path(CHROMIUM).exists():
        return f"{CHROMIUM} is absent (apt-get install -y chromium; .ci/run does)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright package is not installed (pip install -e '.[test]')"
    if shutil.which("node") is None and not _driver_present():
        return "playwright's bundled driver is missing"
    return None


def _driver_present() -> bool:
    from playwright._impl._driver import compute_driver_executable

    node, _cli = compute_driver_executable()
    return Path(node).exists()


class Chromium:
    """``with Chromium() as c: c.load(html, png)``: one headless browser for several pages."""

    def __enter__(self) -> Chromium:
        from playwright.sync_api import sync_playwright

        self._pw = sync_playwright().start()
        try:
            self._browser = self._pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS, headless=True)
        except BaseException:
            self._pw.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self._browser.close()
        finally:
            self._pw.stop()

    def load(
        self,
        html: Path,
        screenshot: Path,
        sort_table: str | None = None,
        width: int = 1300,
        full_page: bool = False,
        element: str | None = None,
    ) -> dict[str, Any]:
        """Open ``html`` offline: console errors, page errors, requests that tried the network, the plots, and
        (with ``sort_table``) that table's first column after clicking its header once and twice."""
        errors: list[str] = []
        network: list[str] = []
        context = self._browser.new_context(offline=True, viewport={"width": width, "height": 900})
        try:
            page = context.new_page()
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(f"page error: {e}"))

            def route(r: Any) -> None:
                url = r.request.url
                if url.startswith(("file:", "data:", "blob:", "about:")):
                    r.continue_()
                else:
                    network.append(url)
                    r.abort()

            page.route("**/*", route)
            page.goto(html.resolve().as_uri(), wait_until="load")
            page.wait_for_function(
                "() => Array.from(document.querySelectorAll('[data-plot]'))"
                ".every(e => e.querySelector('svg.main-svg'))",
                timeout=30000,
            )
            page.wait_for_timeout(300)
            plots = page.evaluate(PLOTS_JS)
            screenshot.parent.mkdir(parents=True, exist_ok=True)
            if element:  # just that element, e.g. "#map"
                page.locator(element).screenshot(path=str(screenshot))
            else:
                page.screenshot(path=str(screenshot), full_page=full_page)
            order = _sort_check(page, sort_table) if sort_table else None
        finally:
            context.close()
        return {"errors": errors, "network": network, "plots": plots, "sorted": order}


def _sort_check(page: Any, tid: str) -> dict[str, list[str]]:
    """Click the first header of table ``tid`` twice; its first column's values before and after each click."""
    read = "() => Array.from(document.querySelectorAll('#{0} tbody tr')).map(r => r.cells[{1}].getAttribute('data-v'))"
    out = {"before": page.evaluate(read.format(tid, 0))}
    page.click(f"#{tid} thead th:nth-child(1)")
    out["asc"] = page.evaluate(read.format(tid, 0))
    page.click(f"#{tid} thead th:nth-child(1)")
    out["desc"] = page.evaluate(read.format(tid, 0))
    return out


if __name__ == "__main__":  # python tests/report_browser.py REPORT.html SHOT.png [WIDTH [SELECTOR...]]
    import sys

    a = sys.argv[1:]
    width = int(a[2]) if len(a) > 2 else 1300
    with Chromium() as c:
        for i, sel in enumerate(a[3:] or [None]):
            shot = Path(a[1]) if i == 0 else Path(a[1]).with_stem(f"{Path(a[1]).stem}-{i}")
            res = c.load(Path(a[0]), shot, width=width, element=sel)
    print(res["errors"] or "no console errors", [(p["id"], p["drawn"]) for p in res["plots"]])
