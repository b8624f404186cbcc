"""The report's geometry section: depth, opacity, floaters and surface error per field ×
integrator, with paired verdicts, from the records' geometry figures (bench/stats/geometry.py).

Per scene: the depth-error heat map (the PSNR map's functions, lower is better: ★ the lowest,
≈ where the paired 95 % CI of the difference to it contains 0), the means of every geometry
figure, the paired comparisons of depth error and floaters with the same bootstrap as PSNR
(bench/stats/verdicts.py), each beside the pair's PSNR verdict (opposite verdicts flagged), and an
image grid with the depth-error map beside the colour error. Records without geometry (written
before it existed) are left out of the section, which says how many.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from nvsbench.bench.records.results import STATUS_OK
from nvsbench.bench.report.figures import (
    GRID_VIEWS,
    cell_label,
    error_map,
    grid_cells,
    plot_heatmap,
    stack_panels,
    view_files,
)
from nvsbench.bench.report.frame import budget_swept, pooled_per_view
from nvsbench.bench.report.tables import (
    comparison_columns,
    fold,
    heat_frame,
    heat_table,
    triangular_table,
)
from nvsbench.bench.stats import geometry as G
from nvsbench.bench.stats import verdicts as V

# The figures the paired comparisons test (lower is better for both).
VERDICT_METRICS = ("depth_error", "floaters")
LABELS = {
    "depth_error": "depth error",
    "depth_within": "depth within 1 %",
    "opacity_error": "opacity error",
    "floaters": "floaters",
    "surface_accuracy": "surface accuracy",
    "surface_completeness": "surface completeness",
}
FORMATS = {k: ".4f" for k in G.PER_VIEW_KEYS} | {"depth_within": ".3f"}
DEPTH_HEAT = {
    "value": "depth_error",
    "fmt": ".4f",
    "span": 0.01,
    "label": "the field's lowest − depth error [scene units]",
    "title": "depth error per field × integrator (★ lowest, ≈ CI ties)",
    "lower_is_better": True,
}
# Depth-error map colour scale: black 0 to brightest at this many tolerances (1 % of the
# scene's size each) and above; pixels outside the object (alpha < 0.5) are grey, not scored.
DEPTH_MAP_TOLERANCES = 5.0
NOT_SCORED_GREY = 96


def geometry_frame(records: list[dict]) -> tuple[pd.DataFrame, int]:
    """One row per ok record that carries geometry: its key, the mean of each figure
    (``NaN`` where null) and its per-view maps ``{(seed, view): value}`` in ``<figure>_pv``
    (PSNR's in ``per_view``); and how many ok records carry none."""
    rows, without = [], 0
    for r in records:
        if r.get("status") != STATUS_OK:
            continue
        m = r.get("metrics") or {}
        pv = m.get("per_view") or []
        if not pv or "opacity_error" not in pv[0]:
            without += 1
            continue
        seed = r.get("seed")
        row = {
            "scene": r.get("scene"),
            "field": r.get("field"),
            "integrator": r.get("integrator"),
            "seed": seed,
            "n_color": ((r.get("config") or {}).get("integrator") or {}).get("n_color"),
            "dir": r.get("_dir"),
            "psnr": m.get("psnr"),
            "per_view": {(seed, i): v["psnr"] for i, v in enumerate(pv) if "psnr" in v},
            "eval_s": (r.get("timing") or {}).get("eval_s"),
            "geometry_s": (r.get("timing") or {}).get("geometry_s"),
            "reason": m.get("geometry_reason") or m.get("surface_reason"),
            "aabb": (r.get("dataset") or {}).get("aabb"),
        }
        for k in G.PER_VIEW_KEYS:
            row[k] = np.nan if m.get(k) is None else float(m[k])
            row[f"{k}_pv"] = {(seed, i): v[k] for i, v in enumerate(pv) if v.get(k) is not None}
        rows.append(row)
    return pd.DataFrame(rows), without


def means_table(g: pd.DataFrame) -> str:
    """Each configuration's geometry figures, the mean over seeds (PSNR beside them)."""
    cols = ["psnr", *G.PER_VIEW_KEYS]
    t = g.groupby(["field", "integrator"])[cols].mean().reset_index()
    t.insert(2, "seeds", g.groupby(["field", "integrator"]).seed.nunique().values)
    t = t.rename(columns={"psnr": "PSNR", **LABELS})
    fmt = ("", "", ".0f", ".2f", *(FORMATS[k] for k in G.PER_VIEW_KEYS))
    return t.to_markdown(index=False, floatfmt=fmt)


def paired_geometry(g: pd.DataFrame) -> list[dict]:
    """Every pair (integrators on one field, fields on one integrator) compared on each of
    :data:`VERDICT_METRICS` (A − B, paired by seed and view), beside its PSNR verdict."""
    rows = []
    for same, value, a_name, b_name, grp in V.method_pairs(g):
        other = "integrator" if same == "field" else "field"
        ga, gb = grp[grp[other] == a_name], grp[grp[other] == b_name]
        pa, pb = V.paired_samples(pooled_per_view(ga), pooled_per_view(gb))
        psnr_verdict = V.compare(pa, pb).verdict if len(pa) else "n/a"
        for k in VERDICT_METRICS:
            a, b = V.paired_samples(pooled_per_view(ga, f"{k}_pv"), pooled_per_view(gb, f"{k}_pv"))
            if not len(a):
                continue
            c = V.compare(a, b)
            verdict = V.lower_is_better_verdict(c)
            rows.append(
                {
                    same: value,
                    "figure": LABELS[k],
                    "A": a_name,
                    "B": b_name,
                    **comparison_columns(c, "Δ", "+.4f"),
                    "A is": verdict,
                    "A's PSNR is": psnr_verdict,
                    "opposite": "yes" if {verdict, psnr_verdict} == {V.BETTER, V.WORSE} else "",
                }
            )
    return rows


GEOMETRY_MARKS = {V.BETTER: "▲", V.WORSE: "▼", V.NO_DIFFERENCE: "≈"}  # else "·"
GEOMETRY_LEGEND = (
    "Each entry: Δ depth error [scene units] / Δ floaters of the row's A − the column's B; "
    "▲ A lower (better), ▼ A higher (worse): the paired 95% CI excludes 0; ≈ no significant "
    "difference; · too few views × seeds; † the opposite of the pair's PSNR verdict."
)


def geometry_matrices(rows: list[dict]) -> str:
    """:func:`paired_geometry`'s rows as one triangular matrix per field (its integrators) and
    per integrator (its fields), within each n_color when it was swept: each entry the Δ and
    mark of every figure of :data:`VERDICT_METRICS`."""
    found: dict = {}
    for r in rows:
        same = "field" if "field" in r else "integrator"
        key = (r.get("n_color"), same, r[same])
        found.setdefault(key, {}).setdefault((r["A"], r["B"]), {})[r["figure"]] = r

    def entry(figs: dict) -> str:
        return " / ".join(
            f"{f['Δ (A − B)']} {GEOMETRY_MARKS.get(f['A is'], '·')}"
            + ("†" if f["opposite"] else "")
            if (f := figs.get(LABELS[k]))
            else "–"
            for k in VERDICT_METRICS
        )

    parts = []
    for (n, same, value), pairs in found.items():
        head = f"{same} `{value}`" + (f", n_color={n}" if n is not None else "") + ":"
        parts += [head, "", triangular_table(same, pairs, entry), ""]
    return "\n".join(parts).rstrip()


OPPOSITE_NAMED = 12  # the opposite verdicts named in the section's line; the CSV has them all


def opposite_line(opposite: list[dict], n: int, csv_name: str) -> str:
    """How many verdicts on geometry are opposite to the PSNR verdict, the first
    :data:`OPPOSITE_NAMED` named with the field (or integrator) their pair shares."""

    def name(r: dict) -> str:
        shared = r.get("field") if "field" in r else r.get("integrator")
        budget = f" n_color={r['n_color']}" if "n_color" in r else ""
        return f"{shared}{budget}: {r['A']} vs {r['B']} ({r['figure']})"

    if not opposite:
        return f"Opposite colour and geometry verdicts: 0 of {n}."
    named = "; ".join(name(r) for r in opposite[:OPPOSITE_NAMED])
    more = len(opposite) - OPPOSITE_NAMED
    return f"Opposite colour and geometry verdicts: {len(opposite)} of {n}: {named}" + (
        f"; and {more} more ({csv_name}, column opposite)." if more > 0 else "."
    )


def _rel(path: Path, start: Path) -> str:
    return os.path.relpath(path, start).replace(os.sep, "/")


def depth_error_map(pred_depth, gt_depth, gt_alpha, limit: float):
    """``|D̂ − D|`` as a colour image (magma, black 0 to brightest at ``limit``), grey where
    the ground truth's alpha is below 0.5 (not scored)."""
    from matplotlib import colormaps
    from PIL import Image

    err = np.abs(np.asarray(pred_depth, float) - np.asarray(gt_depth, float))
    rgb = (colormaps["magma"](np.clip(err / limit, 0.0, 1.0))[..., :3] * 255).astype(np.uint8)
    rgb[np.asarray(gt_alpha) < G.SURFACE_ALPHA] = NOT_SCORED_GREY
    return Image.fromarray(rgb)


def _grey(x, lo: float, hi: float):
    from PIL import Image

    v = np.clip((np.asarray(x, float) - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    return Image.fromarray((255 * v).astype(np.uint8)).convert("RGB")


def _geometry_panel(field: str, cells: list, gt_views: list[dict], limit: float):
    """One field's panel on its view of largest mean depth error: ground truth first, then each
    cell; rows: the render, its colour error, its depth error, its opacity."""
    from PIL import Image, ImageDraw

    from nvsbench.bench.report.figures import GRID_MIN_PX, _font

    def depth_err(c, k):
        sel = gt_views[k]["alpha"] >= G.SURFACE_ALPHA
        return float(np.abs(c[k]["pred_depth"] - gt_views[k]["depth"])[sel].mean())

    k = int(np.argmax([np.mean([depth_err(c, v) for _, c in cells]) for v in range(len(gt_views))]))
    gt = gt_views[k]
    h0, w0 = gt["alpha"].shape
    scale = max(1, -(-GRID_MIN_PX // max(w0, h0)))
    w, h = w0 * scale, h0 * scale
    font, small = _font(12), _font(11)
    label_w, title_h, head_h, gap = 60, 22, 18, 4
    hit = gt["depth"][gt["depth"] > 0]
    lo, hi = (float(hit.min()), float(hit.max())) if hit.size else (0.0, 1.0)
    near_bright = np.where(gt["depth"] > 0, hi + lo - gt["depth"], lo - 1.0)  # no hit: black
    gt_tiles = [
        Image.fromarray(gt["png"]),
        None,
        _grey(near_bright, lo, hi),
        _grey(gt["alpha"], 0, 1),
    ]
    columns = [("ground truth", gt_tiles)]
    for name, c in cells:
        v = c[k]
        columns.append(
            (
                name,
                [
                    Image.fromarray(v["png"]),
                    error_map(v["png"], gt["png"]),
                    depth_error_map(v["pred_depth"], gt["depth"], gt["alpha"], limit),
                    _grey(v["pred_opacity"], 0, 1),
                ],
            )
        )
    row_names = ("view", "colour err", "depth err", "opacity")
    panel = Image.new(
        "RGB",
        (label_w + len(columns) * (w + gap), title_h + head_h + len(row_names) * (h + gap)),
        "white",
    )
    draw = ImageDraw.Draw(panel)
    draw.text(
        (4, 3),
        f"{field}: test view {k} (its largest depth error of 0-{len(gt_views) - 1})",
        fill="black",
        font=font,
    )
    y0 = title_h + head_h
    for r, name in enumerate(row_names):
        draw.text((4, y0 + r * (h + gap) + h // 2 - 6), name, fill="black", font=small)
    for c, (name, tiles) in enumerate(columns):
        x0 = label_w + c * (w + gap)
        draw.text((x0 + 2, title_h), name, fill="black", font=small)
        for r, tile in enumerate(tiles):
            if tile is not None:
                panel.paste(tile.resize((w, h), Image.NEAREST), (x0, y0 + r * (h + gap)))
    return panel


def geometry_grid(g: pd.DataFrame, path: Path, limit: float, n_views: int = GRID_VIEWS) -> bool:
    """A panel per field (stacked), one seed per cell, on the field's view of largest depth
    error among the first ``n_views``: each render with its colour-error map (as the image
    grid's), its depth-error map (magma, black 0 to brightest at ``limit``; grey: alpha < 0.5,
    not scored) and its opacity (black 0, white 1); the ground truth's depth and alpha under
    it (depth: near bright, far dark, no hit black). False where the renders or their arrays
    are missing."""

    from nvsbench.bench.report.figures import _load

    cells = grid_cells(g.assign(status=STATUS_OK))
    if cells.empty or cells.iloc[0].dir is None:
        return False
    gts = view_files(cells.iloc[0].dir, n_views)
    renders = Path(cells.iloc[0].dir) / "renders"
    if not gts or not all((renders / p.name.replace(".png", "_depth.npy")).exists() for p in gts):
        return False
    gt_views = [
        {
            "png": _load(p),
            "depth": np.load(renders / p.name.replace(".png", "_depth.npy")),
            "alpha": np.load(renders / p.name.replace(".png", "_alpha.npy")),
        }
        for p in gts
    ]
    swept, panels = budget_swept(cells), []
    for field, fg in cells.groupby("field", sort=True):
        shown = []
        for row in fg.itertuples():
            d = Path(row.dir) / "renders"
            views = []
            for p in gts:
                stem = p.name.replace("gt_", "render_").replace(".png", "")
                paths = [d / f"{stem}.png", d / f"{stem}_depth.npy", d / f"{stem}_opacity.npy"]
                if not all(q.exists() for q in paths):
                    break
                views.append(
                    {
                        "png": _load(paths[0]),
                        "pred_depth": np.load(paths[1]),
                        "pred_opacity": np.load(paths[2]),
                    }
                )
            if len(views) == len(gts):
                shown.append((cell_label(row, swept), views))
        if shown:
            panels.append(_geometry_panel(str(field), shown, gt_views, limit))
    return stack_panels(panels, path)


def _cost_line(frame: pd.DataFrame) -> str | None:
    """The geometry figures' share of each cell's evaluation time (median and largest)."""
    share = (frame.geometry_s / frame.eval_s).dropna()
    if share.empty:
        return None
    return (
        f"The geometry figures took {100 * share.median():.1f} % of a cell's evaluation time "
        f"(median over {len(share)} cells; largest {100 * share.max():.1f} %; "
        "timing.geometry_s of timing.eval_s)."
    )


def _scene_lines(scene, g: pd.DataFrame, fig_dir: Path, md_dir: Path) -> list[str]:
    tag = str(scene).replace("/", "_")
    lines = [f"### Geometry: scene `{scene}`", ""]
    swept = budget_swept(g)
    if g.integrator.nunique() > 1 and not swept and g.depth_error.notna().any():
        heat = heat_frame(g, "depth_error", "depth_error_pv", lower_is_better=True)
        p = fig_dir / f"{tag}_depth_heatmap.png"
        plot_heatmap(heat, p, DEPTH_HEAT)
        lines += [
            "Depth error, field × integrator [scene units]: the mean over seeds and, in "
            "brackets, Δ to the field's lowest (bold); ≈: within noise of the lowest, the paired "
            "95% CI of the difference contains 0.",
            "",
            heat_table(heat, "depth_error", ".4f"),
            "",
            f"![depth-error heat map: Δ to each field's lowest]({_rel(p, md_dir)})",
            "",
        ]
    lines += ["Geometry figures, the mean over seeds:", ""]
    lines += fold(means_table(g), "Every cell's geometry figures")
    parts = g.groupby("n_color") if swept else [(None, g)]
    rows = []
    for n, part in parts:
        for row in paired_geometry(part):
            rows.append(({"n_color": int(n)} if swept else {}) | row)
    if rows:
        opposite = [r for r in rows if r["opposite"]]
        csv = fig_dir / f"{tag}_geometry_pairs.csv"
        pd.DataFrame(rows).to_csv(csv, index=False)
        lines += [
            "Paired comparisons of depth error and floaters (lower is better), beside the "
            "pair's PSNR verdict. " + GEOMETRY_LEGEND + f" Every pair's Δ, 95% CI and "
            f"verdicts: [{csv.name}]({_rel(csv, md_dir)}).",
            "",
            *fold(
                geometry_matrices(rows),
                f"Every pair's depth-error and floaters verdicts, {len(rows)} in all",
            ),
            opposite_line(opposite, len(rows), csv.name),
            "",
        ]
    scale = G.scene_scale(g.aabb.iloc[0]) if g.aabb.iloc[0] is not None else 1.0
    limit = DEPTH_MAP_TOLERANCES * G.DEPTH_TOLERANCE * scale
    p = fig_dir / f"{tag}_geometry_grid.png"
    if geometry_grid(g, p, limit):
        lines += [
            "Test views, a panel per field (lowest seed) on its view of largest depth error: "
            "each render, its colour error |render − gt| (as the image grid), its depth error "
            f"|D̂ − D| (magma, black 0 to bright {limit:.3g} scene units = "
            f"{100 * DEPTH_MAP_TOLERANCES * G.DEPTH_TOLERANCE:g} % of the scene box's "
            "diagonal; grey: alpha < 0.5, not scored) and its opacity (black 0, white 1); "
            "the ground truth's depth and alpha under it.",
            "",
            f"![geometry grid]({_rel(p, md_dir)})",
            "",
        ]
    return lines


def geometry_section(records: list[dict], fig_dir: Path, md_dir: Path) -> list[str]:
    """The report's geometry section (nothing when no record carries geometry)."""
    frame, without = geometry_frame(records)
    if frame.empty:
        return []
    lines = [
        "## Geometry",
        "",
        "Each test view scored on the scene's exact geometry (bench/stats/geometry.py, protocol "
        f"{G.PROTOCOL['name']}): depth error = mean |D̂ − D| where the ground truth's alpha "
        "≥ 0.5 and it has a depth, D̂ = Σwt / Σw the rendered depth normalised by the "
        "rendered opacity, along the camera's −Z; depth within 1 % = the share of those "
        f"pixels within {G.DEPTH_TOLERANCE:g} × the scene box's diagonal; opacity error = "
        "mean |Ô − α|; floaters = mean Ô where α = 0; surface accuracy / completeness = mean "
        "distance of the back-projected D̂ (Ô ≥ 0.5) to the mesh / of the visible mesh to "
        "them, in scene units.",
        "",
    ]
    cost_line = _cost_line(frame)
    if cost_line:
        lines += [cost_line, ""]
    if without:
        lines += [
            f"{without} ok record(s) carry no geometry (written before it) and are left out.",
            "",
        ]
    reasons = sorted({r for r in frame.reason.dropna()})
    if reasons:
        lines += ["Figures recorded null: " + "; ".join(reasons) + ".", ""]
    for scene, g in frame.groupby("scene"):
        lines += _scene_lines(scene, g, Path(fig_dir), Path(md_dir))
    return lines
