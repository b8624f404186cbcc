"""The report as one HTML page (``nvs-report … --html``), built from the markdown's own lines
and the same records' frame; it opens from disk with no server and no network.

Every markdown section is carried over (headings, paragraphs, lists, figures, folded blocks) and
every table becomes sortable (click a header; numbers sort as numbers). Each scene gains three
interactive parts, drawn by the small script below (plain JavaScript, no library):

- the field × integrator heat map as a coloured table (Δ PSNR to the field's best),
- the anytime curves as small multiples in inline SVG, a panel per field on shared axes, a
  colour per integrator; hovering a point reads its cell, seconds and PSNR,
- an image comparison: any two cells (A, B) on any test view, a slider wiping A over B, beside
  the ground truth.

The renders the comparison shows are copied into the figures folder (``views/``) beside the
page; everything else is inside the page.
"""

from __future__ import annotations

import html
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from nvsbench.bench.report.figures import (
    GRID_VIEWS,
    cell_label,
    grid_cells,
    integrator_colours,
    view_files,
)
from nvsbench.bench.report.frame import budget_swept
from nvsbench.bench.report.tables import has_lpips

HEAT_INTRO = "PSNR, field × integrator:"  # the markdown heat map's lead-in (report.py)
SKIPPED_FIGURES = ("PSNR vs training seconds", "heat map")  # drawn interactively instead
# The markdown's captions of those figures (writer.py): left out with them, not left orphaned.
SKIPPED_CAPTIONS = ("Anytime curves, a panel per field",)


def _hex(rgba) -> str:
    return "#" + "".join(f"{int(round(255 * c)):02x}" for c in rgba[:3])


def _num(v):
    return None if v is None or (isinstance(v, float) and not np.isfinite(v)) else float(v)


def _inline(text: str) -> str:
    """Markdown inline markup → HTML: escaping, ``code``, **bold**, [links](url)."""
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    out = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", out)
    return re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', out)


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _table(rows: list[str]) -> str:
    head = _cells(rows[0])
    body = [_cells(r) for r in rows[2:]]
    aligns = ["right" if c.strip().endswith(":") else "left" for c in _cells(rows[1])]
    th = "".join(f"<th>{_inline(h)}</th>" for h in head)
    tr = "".join(
        "<tr>"
        + "".join(
            f'<td style="text-align:{a}">{_inline(c)}</td>'
            for c, a in zip(r, aligns + ["left"] * len(r), strict=False)
        )
        + "</tr>"
        for r in body
    )
    return f'<table class="sortable"><thead><tr>{th}</tr></thead><tbody>{tr}</tbody></table>'


def markdown_to_html(lines: list[str], widgets: dict[str, str]) -> str:
    """The report's markdown (the subset it writes) → HTML; ``widgets[scene]`` goes right after
    that scene's heading, and its heat map (lead-in, table, figure) is left to the widget."""
    lines = "\n".join(lines).split("\n")  # a section may hand over a whole table as one string
    out, para, i = [], [], 0
    skip_heat = False

    def flush():
        if para:
            out.append(f"<p>{_inline(' '.join(para))}</p>")
            para.clear()

    while i < len(lines):
        line = lines[i]
        s = line.strip()
        if s.startswith("|") and i + 1 < len(lines) and set(lines[i + 1].strip()) <= set("|:- "):
            flush()
            rows = []
            while i < len(lines) and lines[i].strip().startswith("|"):
                rows.append(lines[i])
                i += 1
            if skip_heat:
                skip_heat = False
            else:
                out.append(_table(rows))
            continue
        i += 1
        if not s:
            flush()
        elif m := re.match(r"^(#{1,4}) (.*)$", s):
            flush()
            n, text = len(m.group(1)), m.group(2)
            out.append(f"<h{n}>{_inline(text)}</h{n}>")
            sm = re.match(r"^Scene `(.+)`$", text)
            if sm and sm.group(1) in widgets:
                out.append(widgets[sm.group(1)])
        elif m := re.match(r"^!\[([^\]]*)\]\(([^)]+)\)$", s):
            flush()
            if not m.group(1).startswith(SKIPPED_FIGURES):
                out.append(f'<img class="fig" alt="{html.escape(m.group(1))}" src="{m.group(2)}">')
        elif s.startswith(("<details>", "</details>")):
            flush()  # the report's own folding markup; its summary's inline markup converted
            sm = re.match(r"^<details><summary>(.*)</summary>$", s)
            out.append(f"<details><summary>{_inline(sm.group(1))}</summary>" if sm else s)
        elif s.startswith("- "):
            flush()
            items = [s[2:]]
            while i < len(lines) and lines[i].strip().startswith("- "):
                items.append(lines[i].strip()[2:])
                i += 1
            out.append("<ul>" + "".join(f"<li>{_inline(t)}</li>" for t in items) + "</ul>")
        elif s.startswith(HEAT_INTRO) and widgets:
            flush()
            skip_heat = True
        elif s.startswith(SKIPPED_CAPTIONS):
            flush()
        else:
            para.append(s)
    flush()
    return "\n".join(out)


def _copy_views(scene, g: pd.DataFrame, views_dir: Path, page_dir: Path):
    """Copy the comparison's renders beside the page; ``(gt sources, cell entries)``."""
    cells = grid_cells(g)
    if cells.empty:
        return [], []
    gts = view_files(cells.iloc[0].dir, GRID_VIEWS)
    tag = re.sub(r"[^A-Za-z0-9_.-]", "_", str(scene))
    views_dir.mkdir(parents=True, exist_ok=True)

    def copy(src: Path, name: str) -> str:
        dst = views_dir / name
        shutil.copyfile(src, dst)
        return dst.relative_to(page_dir).as_posix()

    gt_src = [copy(p, f"{tag}_gt_{k}.png") for k, p in enumerate(gts)]
    swept = (
        "n_color" in cells and cells.groupby(["field", "integrator"]).n_color.nunique().max() > 1
    )
    entries = []
    for row in cells.itertuples():
        paths = [Path(row.dir) / "renders" / p.name.replace("gt_", "render_") for p in gts]
        if not gts or not all(p.exists() for p in paths):
            continue
        name = f"{row.field} / {cell_label(row, swept)}"
        cid = re.sub(r"[^A-Za-z0-9_.-]", "_", f"{tag}_{row.field}_{cell_label(row, swept)}")
        entries.append(
            {
                "name": name,
                "field": str(row.field),
                "views": [copy(p, f"{cid}_{k}.png") for k, p in enumerate(paths)],
                "view_psnr": [
                    _num((row.per_view or {}).get((row.seed, k))) for k in range(len(gts))
                ],
                "psnr": _num(row.psnr),
                "ssim": _num(row.ssim),
                "lpips": _num(getattr(row, "lpips", None)),
            }
        )
    return gt_src, entries


def scene_data(scene, g: pd.DataFrame, heat: pd.DataFrame, views_dir: Path, page_dir: Path):
    """Everything one scene's widgets draw, as JSON-ready data."""
    ok = g[g.status == "ok"]
    integs = sorted(ok.integrator.unique())
    colours = {k: _hex(v) for k, v in integrator_colours(integs).items()}
    swept = budget_swept(ok)
    curves = [
        {
            "field": str(r.field),
            "integrator": str(r.integrator),
            "label": cell_label(r, swept),
            "seed": int(r.seed) if r.seed is not None else 0,
            "pts": [[float(p["train_s"]), float(p["psnr"])] for p in r.curve if _ok_pt(p)],
        }
        for r in ok.itertuples()
        if r.curve
    ]
    gt, cells = _copy_views(scene, g, views_dir, page_dir)
    return {
        "scene": str(scene),
        "fields": sorted(str(f) for f in ok.field.unique()),
        "integrators": integs,
        "colours": colours,
        "curves": [c for c in curves if c["pts"]],
        "heat": [
            {
                "field": r.field,
                "integrator": r.integrator,
                "psnr": _num(r.psnr),
                "delta": _num(r.delta),
                "best": bool(r.best),
                "tie": bool(r.tie),
            }
            for r in heat.itertuples()
        ],
        "gt": gt,
        "cells": cells,
        "lpips": has_lpips(ok),
    }


def _ok_pt(p: dict) -> bool:
    """A curve point the log-x plot can draw: finite PSNR, positive seconds."""
    psnr, t = _num(p.get("psnr")), _num(p.get("train_s"))
    return psnr is not None and t is not None and t > 0


def _widget(k: int) -> str:
    """One scene's containers; the script fills them from ``NVS_DATA[k]``."""
    return f"""<div class="nvs-scene" data-k="{k}">
<h3>Heat map: Δ PSNR to each field's best</h3>
<p class="note">Each entry: test PSNR (mean over seeds) and Δ to its field's best (★);
≈ where the paired 95% CI of the difference to the best contains 0. Darker: further from the
best.</p>
<div class="heat"></div>
<h3>Anytime curves</h3>
<p class="note">Held-out PSNR against training seconds (log), a panel per field on shared
axes, a colour per integrator. Hover a point to read it.</p>
<div class="legend"></div><div class="curves"></div>
<h3>Compare two cells</h3>
<p class="note">Drag the slider: A (left of the line) over B (right), ground truth beside.</p>
<div class="compare">
<label>A <select class="cmp-a"></select></label>
<label>B <select class="cmp-b"></select></label>
<label>view <select class="cmp-view"></select></label>
<div class="cmp-row">
<div class="cmp-stage"><img class="cmp-img-b" alt="B"><div class="cmp-clip"><img class="cmp-img-a"
alt="A"></div><div class="cmp-line"></div></div>
<div class="cmp-gt"><img class="cmp-img-gt" alt="ground truth"><div>ground truth</div></div>
</div>
<input class="cmp-slider" type="range" min="0" max="100" value="50">
<div class="cmp-caption"></div>
</div>
</div>"""


ASSETS = Path(__file__).with_name("html")  # html.css / .js, inlined in the page


def write_html(
    md_lines: list[str],
    df: pd.DataFrame,
    heats: dict,
    out: Path,
    fig_dir: Path,
    title: str,
) -> Path:
    """Write ``out`` (the HTML page) from the markdown's lines, the records' frame and each
    scene's heat-map frame; the comparison's renders go to ``fig_dir / "views"``."""
    out = Path(out)
    views_dir = Path(fig_dir) / "views"
    if views_dir.exists():
        shutil.rmtree(views_dir)
    data, widgets = [], {}
    if not df.empty:
        for k, (scene, g) in enumerate(df.groupby("scene")):
            data.append(
                scene_data(scene, g, heats.get(scene, pd.DataFrame()), views_dir, out.parent)
            )
            widgets[str(scene)] = _widget(k)
    blob = json.dumps(data, allow_nan=False, default=_json_default).replace("</", "<\\/")
    body = markdown_to_html(md_lines, widgets)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<title>{html.escape(title)}</title>
<style>{ASSETS.with_suffix(".css").read_text()}</style></head>
<body>
{body}
<div id="nvs-tip"></div>
<script type="application/json" id="nvs-data">{blob}</script>
<script>{ASSETS.with_suffix(".js").read_text()}</script>
</body></html>
"""
    out.write_text(page, encoding="utf-8")
    return out


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
