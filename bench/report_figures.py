"""The report's figures: PSNR against train time, against colour samples, the anytime curves
(matplotlib, Agg), and the image grid of test views with per-pixel error maps (PIL).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from nvsbench.bench.results import STATUS_OK

GRID_VIEWS = 3  # test views shown per cell in the image grid
GRID_MIN_PX = 128  # each view is enlarged (integer factor, at least 2x) to at least this size
ERROR_MAP_MAX = 0.25  # error-map colour scale: |render - gt| of 0.25 (of 1) and above is brightest


def plot_psnr_vs_time(df: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    markers = dict(zip(sorted(df.integrator.unique()), "osD^vP*X", strict=False))
    for f, g in df.groupby("field"):
        for integ, h in g.groupby("integrator"):
            ax.scatter(
                h.train_s, h.psnr, marker=markers.get(integ, "o"), label=f"{f} / {integ}", s=30
            )
    ax.set_xlabel("train time [s]")
    ax.set_ylabel("test PSNR [dB]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_curves(ok: pd.DataFrame, path: Path) -> bool:
    """Anytime curves: held-out PSNR against training seconds (log x), one colour per field,
    one line style and marker per integrator, every seed drawn, legend outside the axes."""
    have = ok[ok.curve.map(bool)]
    if have.empty:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fields, integs = sorted(have.field.unique()), sorted(have.integrator.unique())
    colours = {f: plt.get_cmap("tab10")(i % 10) for i, f in enumerate(fields)}
    styles = dict(zip(integs, ["-", "--", ":", "-.", (0, (5, 1, 1, 1))] * 4, strict=False))
    markers = dict(zip(integs, "osD^vP*X" * 2, strict=False))
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for (f, integ), g in have.groupby(["field", "integrator"]):
        for k, curve in enumerate(g.curve):
            ax.plot(
                [p["train_s"] for p in curve],
                [p["psnr"] for p in curve],
                color=colours[f],
                linestyle=styles[integ],
                marker=markers[integ],
                markersize=3,
                linewidth=1.2,
                label=f"{f} / {integ}" if k == 0 else None,
            )
    ax.set_xscale("log")
    ax.set_xlabel("training time [s] (curve evaluation excluded)")
    ax.set_ylabel("held-out PSNR [dB]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return True


def plot_psnr_vs_samples(df: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for (f, integ), g in df.groupby(["field", "integrator"]):
        g = g.sort_values("color_evals")
        ax.plot(g.color_evals, g.psnr, marker="o", label=f"{f} / {integ}")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("colour evaluations per ray (test)")
    ax.set_ylabel("test PSNR [dB]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def error_map(render, gt):
    """Per-pixel error ``|render − gt|`` (mean over RGB) as a colour image (magma, 0 to
    :data:`ERROR_MAP_MAX`), the same scale for every tile."""
    from matplotlib import colormaps
    from PIL import Image

    err = np.abs(np.asarray(render, float) - np.asarray(gt, float)).mean(axis=-1) / 255.0
    rgba = colormaps["magma"](np.clip(err / ERROR_MAP_MAX, 0.0, 1.0))
    return Image.fromarray((rgba[..., :3] * 255).astype(np.uint8))


def image_grid(df: pd.DataFrame, path: Path, n_views: int = GRID_VIEWS) -> bool:
    """Ground truth (first row) and each successful cell's renders on the same test views, each
    render followed by its per-pixel error map; views enlarged to at least GRID_MIN_PX."""
    from PIL import Image, ImageDraw

    ok = df[df.status == STATUS_OK].sort_values(["field", "integrator", "seed"])
    if ok.empty:
        return False
    first = Path(ok.iloc[0].dir) / "renders"
    gts = sorted(first.glob("gt_*.png"))[:n_views]
    if not gts:
        return False
    gt_imgs = [Image.open(p).convert("RGB") for p in gts]
    rows = [("ground truth", [(g, None) for g in gt_imgs])]
    for _, row in ok.iterrows():
        d = Path(row.dir) / "renders"
        paths = [d / p.name.replace("gt_", "render_") for p in gts]
        if all(p.exists() for p in paths):
            imgs = [Image.open(p).convert("RGB") for p in paths]
            label = f"{row.field} / {row.integrator}" + (f" s{row.seed}" if row.seed else "")
            rows.append(
                (label, [(im, error_map(im, g)) for im, g in zip(imgs, gt_imgs, strict=True)])
            )
    w0, h0 = gt_imgs[0].size
    scale = max(2, -(-GRID_MIN_PX // max(w0, h0)))  # at least 2x, integer (no resampling blur)
    w, h = w0 * scale, h0 * scale
    label_w, gap = 170, 6
    pair_w = 2 * w + gap
    canvas = Image.new("RGB", (label_w + pair_w * len(gts), h * len(rows)), "white")
    draw = ImageDraw.Draw(canvas)
    for r, (label, tiles) in enumerate(rows):
        draw.text((4, r * h + h // 2 - 5), label, fill="black")
        for c, (img, err) in enumerate(tiles):
            x = label_w + c * pair_w
            canvas.paste(img.resize((w, h), Image.NEAREST), (x, r * h))
            if err is not None:
                canvas.paste(err.resize((w, h), Image.NEAREST), (x + w, r * h))
    canvas.save(path)
    return True
