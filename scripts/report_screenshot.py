"""Screenshot an HTML report (``nvs-report … --html``) in headless Chromium.

    .venv/bin/python scripts/report_screenshot.py reports/quick.html

writes ``reports/quick_html.png`` beside the page (``-o`` to choose): the first scene's
interactive part (heat map, curves with one point hovered, the image comparison). With
``--full``, the whole page. Needs Chromium and websocket-client (see bench/report/browser.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nvsbench.bench.report import browser


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("page", type=Path, help="the report's .html")
    ap.add_argument("-o", "--out", type=Path, default=None, help="PNG (default <page>_html.png)")
    ap.add_argument("--full", action="store_true", help="the whole page, not the first scene")
    ap.add_argument("--width", type=int, default=1280)
    a = ap.parse_args(argv)
    if not a.page.is_file():
        print(f"report_screenshot: {a.page}: no such page (write it with nvs-report --html)")
        return 2
    why = browser.unavailable()
    if why:
        print(f"report_screenshot: {why}", file=sys.stderr)
        return 2
    out = a.out or a.page.with_name(f"{a.page.stem}_html.png")
    with browser.Browser(width=a.width, height=1000) as b:
        b.open(a.page)
        errors = b.console_errors()
        if errors:
            print("report_screenshot: console errors: " + " | ".join(errors), file=sys.stderr)
            return 1
        selector = None if a.full else ".nvs-scene"
        if not a.full and b.evaluate("document.querySelectorAll('circle.pt').length"):
            # hover the last point of the first panel: its tooltip shows in the picture
            b.hover(".curves svg circle.pt:last-of-type")
        b.screenshot(out, selector=selector, full=a.full)
    print(f"report_screenshot: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
