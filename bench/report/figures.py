"""The report's figures, as small multiples: one panel per field with a colour per integrator
(shared axes, one legend for the figure) for the anytime curves, PSNR against train time and
against colour samples; the field × integrator heat map of Δ PSNR to each field's best
(matplotlib, Agg); and the image grid, a panel per field on its hardest test view with a zoomed
crop of the hardest region and the error map beside each render (PIL).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from nvsbench.bench.records.results import STATUS_OK
from nvsbench.bench.report.frame import budget_swept

GRID_VIEWS = 3  # test views the HTML comparison offers per cell (the grid shows the hardest)
GRID_MIN_PX = 128  # each tile is at least this size (integer enlargement, no resampling blur)
GRID_MAX_PX = 160  # ... and larger views are reduced to this size
ERROR_MAP_MAX = 0.25  # error-map colour scale: |render - gt| of 0.25 (of 1) and above is brightest
CROP_FRAC = 4  # the zoomed crop is 1/CROP_FRAC of the view's side (at least CROP_MIN_PX)
CROP_MIN_PX = 8
PANEL_COLS = 3  # small multiples: panels per row
PANEL_SIZE = (3.4, 2.6)  # inches per panel


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def integrator_colours(integrators) -> dict:
    """One colour per integrator (tab10, in sorted order), the same in every panel and figure."""
    plt = _plt()
    cmap = plt.get_cmap("tab10")
    return {i: cmap(k % 10) for k, i in enumerate(sorted(integrators))}


def _panels(fields: list[str], sharey: bool = True):
    """A figure with one axes per field, ``PANEL_COLS`` across, shared axes; unused axes off."""
    plt = _plt()
    n = len(fields)
    cols = min(PANEL_COLS, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(PANEL_SIZE[0] * cols, PANEL_SIZE[1] * rows + 0.6),
        sharex=True,
        sharey=sharey,
        squeeze=False,
    )
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    for ax, f in zip(flat, fields, strict=False):
        ax.set_title(f, fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.tick_params(labelsize=8)
    # x labels on the bottom panel of each column (the panel above an unused axes included)
    for k, ax in enumerate(flat[:n]):
        ax.tick_params(labelbottom=k + cols >= n)
    return fig, flat[:n]


LINE_STYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1)), (0, (1, 3)))


def _finish(
    fig, colours: dict, path: Path, xlabel: str, ylabel: str, styles: dict | None = None
) -> None:
    """Axis labels, the one legend (a colour per integrator, a line style per colour budget
    where ``styles`` is given) above the panels, and the file."""
    plt = _plt()
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=c, marker="o", markersize=4, linewidth=1.5, label=i)
        for i, c in colours.items()
    ] + [
        Line2D([], [], color="0.3", linestyle=ls, linewidth=1.5, label=f"n_color={int(n)}")
        for n, ls in (styles or {}).items()
    ]
    fig.supxlabel(xlabel, fontsize=9)
    fig.supylabel(ylabel, fontsize=9)
    fig.legend(
        handles=handles,
        loc="lower center",
        ncol=min(len(handles), 4),
        fontsize=8,
        frameon=False,
        bbox_to_anchor=(0.5, 1.0),
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_psnr_vs_time(df: pd.DataFrame, path: Path) -> None:
    """Test PSNR against train seconds (log x), a panel per field, a colour per integrator;
    each seed a dot."""
    fields = sorted(df.field.unique())
    colours = integrator_colours(df.integrator.unique())
    fig, axes = _panels(fields)
    for ax, f in zip(axes, fields, strict=True):
        for integ, h in df[df.field == f].groupby("integrator"):
            ax.scatter(h.train_s, h.psnr, color=colours[integ], s=22, zorder=3)
        ax.set_xscale("log")
    _finish(fig, colours, path, "train time [s] (log)", "test PSNR [dB]")


def plot_curves(ok: pd.DataFrame, path: Path) -> bool:
    """Anytime curves: held-out PSNR against training seconds (log x), a panel per field, a
    colour per integrator (one line per integrator and seed in a panel) and, where n_color was
    swept, a line style per colour budget."""
    have = ok[ok.curve.map(bool)]
    if have.empty:
        return False
    fields = sorted(have.field.unique())
    colours = integrator_colours(have.integrator.unique())
    budgets = sorted(have.n_color.dropna().unique()) if budget_swept(have) else []
    styles = dict(zip(budgets, LINE_STYLES * 4, strict=False))
    fig, axes = _panels(fields)
    for ax, f in zip(axes, fields, strict=True):
        for row in have[have.field == f].itertuples():
            ax.plot(
                [p["train_s"] for p in row.curve],
                [p["psnr"] for p in row.curve],
                color=colours[row.integrator],
                linestyle=styles.get(row.n_color, "-"),
                marker="o",
                markersize=2.5,
                linewidth=1.2,
            )
        ax.set_xscale("log")
    _finish(
        fig,
        colours,
        path,
        "training time [s] (log; curve evaluation excluded)",
        "held-out PSNR [dB]",
        styles,
    )
    return True


def plot_psnr_vs_samples(df: pd.DataFrame, path: Path) -> None:
    """Test PSNR against colour evaluations per ray (log2 x), a panel per field, a colour per
    integrator; a line through a configuration's colour budgets where n_color was swept."""
    fields = sorted(df.field.unique())
    colours = integrator_colours(df.integrator.unique())
    fig, axes = _panels(fields)
    for ax, f in zip(axes, fields, strict=True):
        for integ, g in df[df.field == f].groupby("integrator"):
            g = g.groupby("color_evals", as_index=False).psnr.mean().sort_values("color_evals")
            ax.plot(g.color_evals, g.psnr, color=colours[integ], marker="o", markersize=4)
        ax.set_xscale("log", base=2)
    _finish(fig, colours, path, "colour evaluations per ray (test, log2)", "test PSNR [dB]")


# How the heat map reads a metric: its column, number format, colour-scale span at least,
# colour-bar label and title; PSNR's by default (higher is better).
PSNR_HEAT = {
    "value": "psnr",
    "fmt": ".2f",
    "span": 1.0,
    "label": "Δ PSNR to the field's best [dB]",
    "title": "test PSNR per field × integrator (★ best, ≈ CI cannot separate)",
    "lower_is_better": False,
}


def plot_heatmap(heat: pd.DataFrame, path: Path, spec: dict = PSNR_HEAT) -> bool:
    """Field (rows) × integrator (columns): colour = Δ PSNR to the field's best (0 brightest),
    text = PSNR and Δ; ★ the best, ≈ where the paired CI cannot separate it from the best.
    Another metric's map by its ``spec`` (:data:`PSNR_HEAT`'s keys); where lower is better the
    colour is −Δ, so the best is brightest there too."""
    if heat.empty:
        return False
    plt = _plt()
    value, fmt = spec["value"], spec["fmt"]
    sign = -1.0 if spec["lower_is_better"] else 1.0
    fields, integs = sorted(heat.field.unique()), sorted(heat.integrator.unique())
    delta = np.full((len(fields), len(integs)), np.nan)
    fig, ax = plt.subplots(figsize=(1.05 * len(integs) + 1.8, 0.5 * len(fields) + 1.4))
    for r in heat.to_dict("records"):
        delta[fields.index(r["field"]), integs.index(r["integrator"])] = sign * r["delta"]
    lo = min(-spec["span"], float(np.nanmin(delta)))
    im = ax.imshow(delta, cmap="viridis", vmin=lo, vmax=0.0, aspect="auto")
    for r in heat.to_dict("records"):
        i, j = fields.index(r["field"]), integs.index(r["integrator"])
        mark = " ★" if r["best"] else (" ≈" if r["tie"] else "")
        v = format(r[value], fmt)
        text = f"{v}{mark}\n{r['delta']:+{fmt}}" if not r["best"] else f"{v}{mark}\nbest"
        dark = sign * r["delta"] < lo + 0.55 * (0 - lo)
        ax.text(j, i, text, ha="center", va="center", fontsize=7, color="white" if dark else "k")
    ax.set_xticks(range(len(integs)), integs, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(fields)), fields, fontsize=8)
    cb = fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02)
    cb.set_label(spec["label"], fontsize=8)
    cb.ax.tick_params(labelsize=7)
    ax.set_title(spec["title"], fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return True


def error_map(render, gt):
    """Per-pixel error ``|render − gt|`` (mean over RGB) as a colour image (magma, 0 to
    :data:`ERROR_MAP_MAX`), the same scale for every tile."""
    from matplotlib import colormaps
    from PIL import Image

    err = np.abs(np.asarray(render, float) - np.asarray(gt, float)).mean(axis=-1) / 255.0
    rgba = colormaps["magma"](np.clip(err / ERROR_MAP_MAX, 0.0, 1.0))
    return Image.fromarray((rgba[..., :3] * 255).astype(np.uint8))


def _font(size: int = 12):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the fixed bitmap font
        return ImageFont.load_default()


def grid_cells(df: pd.DataFrame) -> pd.DataFrame:
    """The cells the grid and the HTML comparison show: every successful field × integrator
    (and n_color, when swept) on its lowest seed that saved renders."""
    ok = df[df.status == STATUS_OK].sort_values(["field", "integrator", "seed"])
    keys = ["field", "integrator"] + (["n_color"] if budget_swept(ok) else [])
    return ok.groupby(keys, dropna=False, sort=True).head(1)


def _has(v) -> bool:
    return v is not None and not (isinstance(v, float) and np.isnan(v))


def view_files(first_dir: Path, n_views: int = GRID_VIEWS) -> list[Path]:
    return sorted((Path(first_dir) / "renders").glob("gt_*.png"))[:n_views]


def _load(path: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


def hardest_box(errors: list[np.ndarray], ch: int, cw: int) -> tuple[int, int]:
    """Top-left ``(y, x)`` of the ``ch × cw`` window with the largest summed error over
    ``errors`` (``[H, W]`` maps); the first such window in row-major order on ties."""
    total = np.sum(errors, axis=0)
    s = np.pad(total.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    box = s[ch:, cw:] - s[:-ch, cw:] - s[ch:, :-cw] + s[:-ch, :-cw]
    y, x = np.unravel_index(int(np.argmax(box)), box.shape)
    return int(y), int(x)


def panel_width_for(text: str, font) -> int:
    """The width a panel needs to show ``text`` whole at its title's position."""
    from PIL import Image, ImageDraw

    return int(ImageDraw.Draw(Image.new("RGB", (1, 1))).textlength(text, font=font)) + 12


def _field_panel(field: str, cells: list[tuple[str, list[np.ndarray]]], gts: list[np.ndarray]):
    """One field's panel: its hardest of the given views (the largest mean error over its
    cells), ground
    truth first, then each cell: full render (crop outlined), zoomed crop, error map."""
    from PIL import Image, ImageDraw

    errs = [
        [
            np.abs(imgs[k].astype(float) - gts[k].astype(float)).mean(-1) / 255.0
            for k in range(len(gts))
        ]
        for _, imgs in cells
    ]
    k = int(np.argmax([np.mean([e[v].mean() for e in errs]) for v in range(len(gts))]))
    gt = gts[k]
    h0, w0 = gt.shape[:2]
    ch, cw = min(h0, max(CROP_MIN_PX, h0 // CROP_FRAC)), min(w0, max(CROP_MIN_PX, w0 // CROP_FRAC))
    y, x = hardest_box([e[k] for e in errs], ch, cw)
    scale = max(1, -(-GRID_MIN_PX // max(w0, h0)))
    w, h = w0 * scale, h0 * scale
    font, small = _font(12), _font(11)
    label_w, title_h, head_h, gap = 52, 22, 18, 4
    columns = [("ground truth", gt, None)] + [
        (name, imgs[k], err[k]) for (name, imgs), err in zip(cells, errs, strict=True)
    ]
    title = (
        f"{field}: test view {k} (its hardest of 0-{len(gts) - 1}), zoom rows {y}:{y + ch}, "
        f"columns {x}:{x + cw}"
    )
    width = max(label_w + len(columns) * (w + gap), panel_width_for(title, font))
    panel = Image.new("RGB", (width, title_h + head_h + 3 * (h + gap)), "white")
    draw = ImageDraw.Draw(panel)
    draw.text((4, 3), title, fill="black", font=font)
    y0 = title_h + head_h
    for r, name in enumerate(("view", "zoom", "error")):
        draw.text((4, y0 + r * (h + gap) + h // 2 - 6), name, fill="black", font=small)
    for c, (name, img, err) in enumerate(columns):
        x0 = label_w + c * (w + gap)
        draw.text((x0 + 2, title_h), name, fill="black", font=small)
        full = Image.fromarray(img).resize((w, h), Image.NEAREST)
        ImageDraw.Draw(full).rectangle(
            [x * scale, y * scale, (x + cw) * scale - 1, (y + ch) * scale - 1],
            outline=(230, 30, 30),
            width=2,
        )
        panel.paste(full, (x0, y0))
        crop = Image.fromarray(img[y : y + ch, x : x + cw]).resize((w, h), Image.NEAREST)
        panel.paste(crop, (x0, y0 + h + gap))
        if err is not None:
            panel.paste(error_map(img, gt).resize((w, h), Image.NEAREST), (x0, y0 + 2 * (h + gap)))
        else:  # the error map's scale, under the ground truth
            ramp = np.linspace(0, ERROR_MAP_MAX, w)[None, :, None] * np.ones((12, 1, 3))
            bar = error_map((ramp * 255).round(), np.zeros_like(ramp))
            ye = y0 + 2 * (h + gap)
            panel.paste(bar, (x0, ye + h // 2 - 6))
            draw.text((x0, ye + h // 2 - 22), "|render - gt|", fill="black", font=small)
            draw.text((x0, ye + h // 2 + 8), "0", fill="black", font=small)
            draw.text(
                (x0 + w - 42, ye + h // 2 + 8), f">={ERROR_MAP_MAX:g}", fill="black", font=small
            )
    return panel


def image_grid(df: pd.DataFrame, path: Path, n_views: int = GRID_VIEWS) -> bool:
    """A panel per field (stacked), one seed per cell (:func:`grid_cells`), on that field's
    hardest of the first ``n_views`` test views: ground truth and each integrator's render,
    with the view's hardest region (the window where the field's cells err most) zoomed below
    and the per-pixel error map |render − gt| (magma, black 0 to bright
    :data:`ERROR_MAP_MAX`) under it."""

    cells = grid_cells(df)
    if cells.empty:
        return False
    gts_paths = view_files(cells.iloc[0].dir, n_views)
    if not gts_paths:
        return False
    gts = [_load(p) for p in gts_paths]
    swept, panels = budget_swept(cells), []
    for field, g in cells.groupby("field", sort=True):
        shown = []
        for row in g.itertuples():
            paths = [
                Path(row.dir) / "renders" / p.name.replace("gt_", "render_") for p in gts_paths
            ]
            if all(p.exists() for p in paths):
                shown.append((cell_label(row, swept), [_load(p) for p in paths]))
        if shown:
            panels.append(_field_panel(str(field), shown, gts))
    return stack_panels(panels, path)


def stack_panels(panels: list, path: Path, sep: int = 10) -> bool:
    """PIL panels stacked top to bottom on white, saved to ``path``; False for none."""
    from PIL import Image

    if not panels:
        return False
    canvas = Image.new(
        "RGB",
        (max(p.width for p in panels), sum(p.height for p in panels) + sep * (len(panels) - 1)),
        "white",
    )
    y = 0
    for p in panels:
        canvas.paste(p, (0, y))
        y += p.height + sep
    canvas.save(path)
    return True


def cell_label(row, swept: bool) -> str:
    """A cell's name within its field: the integrator, with its colour budget where n_color
    was swept."""
    n = getattr(row, "n_color", None)
    return str(row.integrator) + (f" n={int(n)}" if swept and _has(n) else "")
