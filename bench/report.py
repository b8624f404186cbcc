"""``nvs-report RESULTS_DIR -o reports/NAME.md``: result records -> markdown tables and figures.

Reads records only (never trains). Writes ``NAME.md`` and its figures in ``NAME_files/``:
per-scene field × integrator tables (PSNR, SSIM, train s, render ms per image, colour and
density evaluations per ray, status), a PSNR-vs-train-time scatter, a PSNR-vs-colour-samples
plot, an image grid (ground truth and every cell on the same test views), the seed-table
comparison, and the papers' published numbers for context. ``--strict`` exits non-zero when a
cell failed, a record is invalid, or fewer cells than ``--expect-cells`` are present.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from nvsbench.bench import published
from nvsbench.bench import verdicts as V
from nvsbench.bench.report_cost import cost_section
from nvsbench.bench.results import STATUS_OK, find_records

# Published numbers, for context only: their scenes, resolutions and budgets differ from ours.
# They live beside the fields' configs, in configs/published/ (bench/published.py reads them):
# the seed study's own numbers, and each paper's mean on NeRF-synthetic (800x800, 8 scenes).
SEED_PUBLISHED = published.seed_published()
PAPERS_PUBLISHED = published.papers_published()
GRID_VIEWS = 3  # test views shown per cell in the image grid
GRID_MIN_PX = 128  # each view is enlarged (integer factor, at least 2x) to at least this size
ERROR_MAP_MAX = 0.25  # error-map colour scale: |render - gt| of 0.25 (of 1) and above is brightest


def load_frame(results_dir: Path) -> tuple[pd.DataFrame, list[dict], list[str]]:
    records, problems = find_records(results_dir)
    rows = []
    for r in records:
        ok = r["status"] == STATUS_OK
        m, t = r.get("metrics", {}), r.get("timing", {})
        ev = r.get("eval_counts", {})
        rows.append(
            {
                "scene": r.get("scene"),
                "field": r.get("field"),
                "integrator": r.get("integrator"),
                "budget": r.get("budget"),
                "seed": r.get("seed"),
                "status": r["status"],
                "psnr": m.get("psnr") if ok else np.nan,
                "ssim": m.get("ssim") if ok else np.nan,
                "train_s": t.get("train_s", np.nan),
                "render_ms": 1000 * t["render_s_per_image"]
                if "render_s_per_image" in t
                else np.nan,
                "color_evals": ev.get("color_evals_per_ray", np.nan),
                "density_evals": ev.get("density_evals_per_ray", np.nan),
                "n_color": (r.get("config", {}).get("integrator") or {}).get("n_color"),
                "steps": (r.get("train") or {}).get("steps_done"),
                "rays_per_s": (r.get("train") or {}).get("rays_per_s", np.nan),
                "n_params": r.get("n_params"),
                "error": r.get("error", ""),
                "curve": r.get("curve"),
                "per_view": {
                    (r.get("seed"), i): v["psnr"]
                    for i, v in enumerate(m.get("per_view") or [])
                    if ok and "psnr" in v
                },
                "dir": r["_dir"],
            }
        )
    return pd.DataFrame(rows), records, problems


def _md(df: pd.DataFrame, floatfmt=".2f") -> str:
    return df.to_markdown(index=False, floatfmt=floatfmt)


def _rel(path: Path, start: Path) -> str:
    return os.path.relpath(path, start).replace(os.sep, "/")


def budget_swept(df: pd.DataFrame) -> bool:
    """True when one field × integrator pair ran at several colour budgets (n_color)."""
    if df.empty:
        return False
    return int(df.groupby(["field", "integrator"]).n_color.nunique(dropna=True).max()) > 1


def scene_table(df: pd.DataFrame) -> str:
    cols = [
        "field",
        "integrator",
        "psnr",
        "ssim",
        "train_s",
        "render_ms",
        "color_evals",
        "density_evals",
        "steps",
        "status",
    ]
    fmt = ("", "", ".2f", ".4f", ".1f", ".1f", ".1f", ".1f", ".0f", "")
    order = ["field", "integrator"]
    if budget_swept(df):
        cols.insert(2, "n_color")
        fmt = fmt[:2] + (".0f",) + fmt[2:]
        order.append("n_color")
    if df.seed.nunique() > 1:
        cols.insert(len(order), "seed")
        fmt = fmt[: len(order)] + (".0f",) + fmt[len(order) :]
        order.append("seed")
    t = df.sort_values(order)[cols].rename(
        columns={
            "psnr": "PSNR",
            "ssim": "SSIM",
            "train_s": "train s",
            "render_ms": "render ms/img",
            "color_evals": "colour evals/ray",
            "density_evals": "density evals/ray",
        }
    )
    return t.to_markdown(index=False, floatfmt=fmt)


def seed_mean_table(ok: pd.DataFrame) -> str | None:
    """Mean ± sample standard deviation over seeds of each configuration that ran several."""
    keys = ["field", "integrator"] + (["n_color"] if budget_swept(ok) else [])
    g = ok.groupby(keys, dropna=False)
    if int(g.seed.nunique().max()) < 2:
        return None
    t = g.agg(
        seeds=("seed", "nunique"),
        psnr=("psnr", "mean"),
        psnr_std=("psnr", "std"),
        ssim=("ssim", "mean"),
        train_s=("train_s", "mean"),
        train_s_std=("train_s", "std"),
    ).reset_index()
    t = t.rename(
        columns={
            "psnr": "PSNR mean",
            "psnr_std": "PSNR std",
            "ssim": "SSIM mean",
            "train_s": "train s mean",
            "train_s_std": "train s std",
        }
    )
    fmt = ("",) * len(keys) + (".0f", ".2f", ".2f", ".4f", ".1f", ".1f")
    return t.to_markdown(index=False, floatfmt=fmt)


def n_color_table(ok: pd.DataFrame, value: str = "psnr", floatfmt: str = ".2f") -> str:
    """``value`` of each field × integrator (rows) at each colour budget n_color (columns)."""
    p = ok.pivot_table(
        index=["field", "integrator"], columns="n_color", values=value, aggfunc="mean"
    )
    p.columns = [f"n_color={int(c)}" for c in p.columns]
    return p.reset_index().to_markdown(index=False, floatfmt=floatfmt)


def config_keys(df: pd.DataFrame) -> list[str]:
    """The columns that name one configuration (its seeds are repeats of it)."""
    return ["field", "integrator"] + (["n_color"] if budget_swept(df) else [])


def pooled_per_view(g: pd.DataFrame) -> dict:
    """``{(seed, view): psnr}`` over every seed's record of one configuration."""
    out: dict = {}
    for pv in g.per_view:
        out.update(pv or {})
    return out


def within_noise_of_best(ok: pd.DataFrame) -> set[tuple[str, str]]:
    """(field, integrator) pairs whose PSNR is within noise of their row's best integrator:
    the paired 95 % CI of the difference to the best contains 0."""
    marks = set()
    for f, g in ok.groupby("field"):
        means = g.groupby("integrator").psnr.mean()
        if len(means) < 2:
            continue
        best = means.idxmax()
        best_pv = pooled_per_view(g[g.integrator == best])
        for integ in means.index.drop(best):
            a, b = V.paired_samples(best_pv, pooled_per_view(g[g.integrator == integ]))
            if len(a) and V.compare(a, b).verdict == V.NO_DIFFERENCE:
                marks.update({(f, best), (f, integ)})
    return marks


def pivot_table(df: pd.DataFrame, value: str) -> str:
    """``value`` per field (rows) × integrator (columns): the mean, ``mean ± std`` when a
    configuration ran several seeds; PSNR entries within noise of their row's best get ≈."""
    marks = within_noise_of_best(df) if value == "psnr" else set()
    cells = {}
    for (f, integ), g in df.groupby(["field", "integrator"]):
        text = V.mean_pm_std(g[value].dropna())
        cells[(f, integ)] = text + (" ≈" if (f, integ) in marks else "")
    fields, integs = sorted(df.field.unique()), sorted(df.integrator.unique())
    rows = [{"field": f, **{i: cells.get((f, i), "") for i in integs}} for f in fields]
    return pd.DataFrame(rows).to_markdown(index=False, colalign=["left"] + ["right"] * len(integs))


def late_gain_table(ok: pd.DataFrame) -> str | None:
    """Per configuration: its steps and the PSNR its curve gained over the second half of
    them (mean ± std over seeds): near 0, the budget let it converge; large, it was still
    improving when the budget ended."""
    rows, keys = [], config_keys(ok)
    for key, g in ok.groupby(keys, dropna=False):
        gains = [V.late_gain(c) for c in g.curve]
        if any(v is None for v, _ in gains):
            continue
        row = key_row(keys, key)
        row["steps"] = max(int(c[-1]["step"]) for c in g.curve)
        row["PSNR gain over the second half (dB)"] = V.mean_pm_std([v for v, _ in gains])
        rows.append(row)
    if not rows:
        return None
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)


def at_time_table(ok: pd.DataFrame, times: list[float]) -> str:
    """PSNR at each training time ``T`` read from each configuration's curves (mean ± std over
    seeds); a configuration that never trained ``T`` s says so."""
    rows, keys = [], config_keys(ok)
    for key, g in ok.groupby(keys, dropna=False):
        row = key_row(keys, key)
        for t in times:
            row[f"PSNR at {t:g} s"] = V.at_time_cell(list(g.curve), t)
        rows.append(row)
    return pd.DataFrame(rows).to_markdown(index=False)


def comparison_columns(c) -> dict:
    """A :class:`~nvsbench.bench.verdicts.Comparison` as table columns: pairs, ΔPSNR, 95 % CI."""
    return {
        "views × seeds": c.n,
        "ΔPSNR (A − B)": f"{c.mean:+.2f}",
        "95% CI": f"[{c.low:+.2f}, {c.high:+.2f}]",
    }


def key_row(keys: list[str], key) -> dict:
    """A groupby key (a scalar for one column) as ``{column: value}``."""
    return dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True))


def paired_comparisons(ok: pd.DataFrame) -> str | None:
    """Every pair of integrators on one field and every pair of fields on one integrator:
    mean ΔPSNR over views × seeds, its paired bootstrap 95 % CI and the verdict."""
    rows = []
    for same, value, a_name, b_name, g in V.method_pairs(ok):
        other = "integrator" if same == "field" else "field"
        a, b = V.paired_samples(
            pooled_per_view(g[g[other] == a_name]),
            pooled_per_view(g[g[other] == b_name]),
        )
        if not len(a):
            continue
        c = V.compare(a, b)
        rows.append(
            {
                same: value,
                "A": a_name,
                "B": b_name,
                **comparison_columns(c),
                "A is": c.verdict,
            }
        )
    return V.pairs_table(rows)


def paired_comparisons_by_budget(ok: pd.DataFrame) -> str | None:
    """:func:`paired_comparisons`, within each colour budget when n_color was swept."""
    if not budget_swept(ok):
        return paired_comparisons(ok)
    parts = []
    for n, g in ok.groupby("n_color"):
        t = paired_comparisons(g)
        if t:
            parts += [f"n_color={int(n)}:", "", t, ""]
    return "\n".join(parts) or None


def one_seed_note(ok: pd.DataFrame) -> str | None:
    """The caveat of a report whose every configuration ran one seed."""
    if ok.empty or int(ok.groupby(config_keys(ok), dropna=False).seed.nunique().max()) > 1:
        return None
    return (
        "Every configuration here ran one seed: its rankings rest on that seed (seed-to-seed "
        "spread is not measured; the paired comparisons below cover views only)."
    )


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


def provenance(records: list[dict]) -> str:
    commits = sorted({(r.get("git") or {}).get("commit") or "unknown" for r in records})
    dirty = sorted(
        {
            (r.get("git") or {}).get("commit") or "unknown"
            for r in records
            if (r.get("git") or {}).get("dirty")
        }
    )
    devices = sorted({(r.get("machine") or {}).get("device", "?") for r in records})
    procs = sorted({(r.get("machine") or {}).get("processor", "?") for r in records})
    threads = sorted({str((r.get("machine") or {}).get("torch_threads", "?")) for r in records})
    caps = sorted(
        {c for r in records if (c := (r.get("machine") or {}).get("cpu_capability")) is not None}
    )
    protos = sorted(
        {(r.get("protocol") or {}).get("name", "?") for r in records if r["status"] == STATUS_OK}
    )
    datasets = sorted(
        {
            f"{r.get('scene', '?')} {((r.get('dataset') or {}).get('files_sha256') or '?')[:12]}"
            for r in records
        }
    )
    v = records[0].get("versions", {}) if records else {}
    lines = [
        f"- protocol: {', '.join(protos)}",
        f"- code: commit {', '.join(c[:12] for c in commits)}"
        + (
            f"; records of {', '.join(c[:12] for c in dirty)} ran with uncommitted code changes"
            if dirty
            else " (committed code, no local changes)"
        ),
        f"- device: {', '.join(devices)}; processor: {', '.join(procs)}; torch threads: "
        f"{', '.join(threads)}" + (f"; torch CPU kernels: {', '.join(caps)}" if caps else ""),
        "- versions: " + ", ".join(f"{k} {val}" for k, val in v.items() if val),
        "- datasets (scene, sha256 of its files): " + ", ".join(datasets),
    ]
    return "\n".join(lines)


def seed_table(df: pd.DataFrame) -> str | None:
    """The seed study's models: our PSNR (mean over seeds) per scene and integrator beside the
    seed's published PSNR."""
    present = df[df.field.isin(SEED_PUBLISHED) & (df.status == STATUS_OK)]
    if present.empty:
        return None
    rows = []
    for (scene, f, integ), g in present.groupby(["scene", "field", "integrator"]):
        label, pub = SEED_PUBLISHED[f]
        rows.append(
            {
                "scene": scene,
                "model": label,
                "field": f,
                "integrator": integ,
                "seeds": g.seed.nunique(),
                "ours PSNR": g.psnr.mean(),
                "seed published PSNR": pub,
            }
        )
    return _md(pd.DataFrame(rows))


# Orderings the seed states beyond its published means: (better, worse, the seed's words).
SEED_EXTRA_CLAIMS = (("ours_grid31", "ours_grid15", "31 grid points over 15"),)


def seed_claims(df: pd.DataFrame) -> str | None:
    """Each ordering the seed's numbers imply between consecutive models (sorted by its
    published PSNR), plus :data:`SEED_EXTRA_CLAIMS`, tested per scene and integrator on our
    records with the paired comparison: holds (our CI says the same), reversed (our CI says the
    opposite) or not resolved (the CI contains 0)."""
    ok = df[df.status == STATUS_OK]
    ranked = sorted(SEED_PUBLISHED, key=lambda f: SEED_PUBLISHED[f][1], reverse=True)
    claims = [
        (
            hi,
            lo,
            f"{SEED_PUBLISHED[hi][0]} {SEED_PUBLISHED[hi][1]:.2f} > "
            f"{SEED_PUBLISHED[lo][0]} {SEED_PUBLISHED[lo][1]:.2f}",
        )
        for hi, lo in zip(ranked[:-1], ranked[1:], strict=True)
    ] + list(SEED_EXTRA_CLAIMS)
    rows = []
    for (scene, integ), g in ok.groupby(["scene", "integrator"]):
        for hi, lo, words in claims:
            a, b = g[g.field == hi], g[g.field == lo]
            if a.empty or b.empty:
                continue
            xa, xb = V.paired_samples(pooled_per_view(a), pooled_per_view(b))
            if not len(xa):
                continue
            c = V.compare(xa, xb)
            verdict = {"better": "holds", "worse": "reversed"}.get(c.verdict, "not resolved")
            rows.append(
                {
                    "scene": scene,
                    "integrator": integ,
                    "the seed's claim": words,
                    "A": hi,
                    "B": lo,
                    **comparison_columns(c),
                    "here": verdict,
                }
            )
    if not rows:
        return None
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)


def papers_table() -> str:
    rows = [
        {"field": f, "paper": p, "PSNR": f"{psnr:.2f}", "SSIM": "" if s is None else f"{s:.3f}"}
        for f, p, psnr, s in PAPERS_PUBLISHED
    ]
    # Formatted here: tabulate's number parsing would round SSIM to the PSNR's 2 places.
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)


def _header_lines(df: pd.DataFrame, records: list[dict], name: str) -> list[str]:
    """Title, cell counts and provenance (or that no record was found)."""
    lines = [f"# Benchmark report: {name}", ""]
    if df.empty:
        return lines + ["No result records found.", ""]
    n_ok = int((df.status == STATUS_OK).sum())
    return lines + [
        f"{len(df)} cells ({n_ok} ok, {len(df) - n_ok} failed) from result records.",
        "",
        "## Provenance",
        "",
        provenance(records),
        "",
    ]


def _scene_table_lines(ok: pd.DataFrame, at_times: list[float] | None) -> list[str]:
    """One scene's tables beyond the cell table: seed note and means, the n_color sweep, the
    field × integrator pivot, PSNR at training times and the late-gain table."""
    lines = []
    note = one_seed_note(ok)
    if note:
        lines += [note, ""]
    means = seed_mean_table(ok) if not ok.empty else None
    if means:
        lines += ["Mean over seeds (std: sample standard deviation):", "", means, ""]
    if not ok.empty and budget_swept(ok):
        lines += [
            "PSNR by colour evaluations per ray (n_color):",
            "",
            n_color_table(ok),
            "",
            "Training seconds by n_color:",
            "",
            n_color_table(ok, "train_s", ".1f"),
            "",
        ]
    if ok.integrator.nunique() > 1 and ok.field.nunique() > 1 and not budget_swept(ok):
        lines += [
            "PSNR, field × integrator (mean ± std over seeds where several ran; ≈: "
            "within noise of the row's best, its paired 95% CI contains 0):",
            "",
            pivot_table(ok, "psnr"),
            "",
        ]
    if at_times and not ok.empty:
        lines += [
            "PSNR at training time T, from each cell's anytime curve (the last "
            "checkpoint at or before T; held-out pixels, see curve_set in the records):",
            "",
            at_time_table(ok, at_times),
            "",
        ]
        late = late_gain_table(ok)
        if late:
            lines += [
                "Still improving when the budget ended? PSNR on the curve's held-out "
                "pixels at the last step minus at the last checkpoint in the first half "
                "of the steps:",
                "",
                late,
                "",
            ]
    return lines


def _scene_figure_lines(scene, g: pd.DataFrame, ok: pd.DataFrame, fig_dir: Path, md_dir: Path):
    """One scene's figures (written into ``fig_dir``) and their markdown links."""
    if ok.empty:
        return []
    tag = str(scene).replace("/", "_")
    p1, p2 = fig_dir / f"{tag}_psnr_vs_time.png", fig_dir / f"{tag}_psnr_vs_samples.png"
    plot_psnr_vs_time(ok, p1)
    plot_psnr_vs_samples(ok, p2)
    lines = [
        f"![PSNR vs train time]({_rel(p1, md_dir)})",
        f"![PSNR vs colour samples]({_rel(p2, md_dir)})",
        "",
    ]
    p4 = fig_dir / f"{tag}_curves.png"
    if plot_curves(ok, p4):
        lines += [f"![PSNR vs training seconds]({_rel(p4, md_dir)})", ""]
    p3 = fig_dir / f"{tag}_grid.png"
    if image_grid(g, p3):
        lines += [
            "Test views: ground truth (top row), then each cell, each render beside "
            f"its error map |render − gt| (magma, black 0 to bright {ERROR_MAP_MAX}).",
            "",
            f"![image grid]({_rel(p3, md_dir)})",
            "",
        ]
    return lines


def _scene_lines(df: pd.DataFrame, at_times, fig_dir: Path, md_dir: Path) -> list[str]:
    """A section per scene (cell table, tables, figures), then every scene's paired
    comparisons in one section."""
    lines, comparisons = [], []
    for scene, g in df.groupby("scene"):
        ok = g[g.status == STATUS_OK]
        lines += [f"## Scene `{scene}`", "", scene_table(g), ""]
        lines += _scene_table_lines(ok, at_times)
        if not ok.empty:
            pc = paired_comparisons_by_budget(ok)
            if pc:
                comparisons += [f"Scene `{scene}`:", "", pc, ""]
        lines += _scene_figure_lines(scene, g, ok, fig_dir, md_dir)
    if comparisons:
        lines += [
            "## Paired comparisons (95% CI)",
            "",
            "ΔPSNR = A − B, the mean over test views × seeds, paired by view and seed; "
            f"95% bootstrap CI (scipy.stats.bootstrap, BCa, {V.N_RESAMPLES} resamples). "
            "better / worse: the CI excludes 0.",
            "",
            *comparisons,
        ]
    return lines


def _failed_lines(df: pd.DataFrame) -> list[str]:
    """The failed cells and their errors."""
    failed = df[df.status != STATUS_OK]
    if failed.empty:
        return []
    return ["## Failed cells", "", _md(failed[["scene", "field", "integrator", "error"]]), ""]


def _seed_study_lines(df: pd.DataFrame) -> list[str]:
    """The seed study's models beside its published PSNR, and which of its orderings hold."""
    st = seed_table(df)
    if not st:
        return []
    lines = [
        "## The seed's linear + square study",
        "",
        "The seed's published numbers come from its own scenes and protocol; "
        "our scenes (generated Lego-like meshes, white background) differ, "
        "so compare orderings, not values.",
        "",
        st,
        "",
    ]
    claims = seed_claims(df)
    if claims:
        lines += [
            "Which of the seed's orderings hold here: each claim A > B tested on our "
            "records with the paired 95% CI above (holds / reversed: the CI excludes 0 "
            "on the claimed / the opposite side). Each cell ran its field's own step "
            "budget; the 'PSNR at T s' tables above compare the same cells at equal "
            "training seconds.",
            "",
            claims,
            "",
        ]
    return lines


def _extra_lines(extra_sections: list[Path] | None) -> list[str]:
    """Each given markdown file that exists, verbatim (e.g. the nvs-perf section)."""
    lines = []
    for sec in extra_sections or []:
        if Path(sec).exists():
            lines += [Path(sec).read_text().strip(), ""]
    return lines


def _papers_lines() -> list[str]:
    """The papers' own NeRF-synthetic means, for context."""
    return [
        "## Published numbers for context",
        "",
        "Mean test PSNR / SSIM on NeRF-synthetic (800×800, 8 scenes, paper-scale GPU "
        "training) as each paper reports them; our scenes, resolution and budgets differ.",
        "",
        papers_table(),
        "",
    ]


def _invalid_lines(problems: list[str]) -> list[str]:
    """The records that could not be read."""
    if not problems:
        return []
    return ["## Invalid records (ignored)", ""] + [f"- {p}" for p in problems] + [""]


def write_report(
    results_dir: Path,
    out: Path,
    title: str | None = None,
    extra_sections: list[Path] | None = None,
    at_times: list[float] | None = None,
) -> tuple[Path, pd.DataFrame, list[str]]:
    """Write the report of ``results_dir``'s records to ``out`` (figures in ``<stem>_files/``);
    return ``(out, the records' frame, the invalid records)``. The markdown is a sequence of
    sections, each a function returning its lines: a new section is one more ``lines +=``."""
    results_dir, out = Path(results_dir), Path(out)
    df, records, problems = load_frame(results_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig_dir = out.parent / f"{out.stem}_files"
    fig_dir.mkdir(exist_ok=True)
    lines = _header_lines(df, records, title or out.stem)
    if not df.empty:
        lines += _scene_lines(df, at_times, fig_dir, out.parent)
        lines += _failed_lines(df)
        lines += _seed_study_lines(df)
    lines += _extra_lines(extra_sections)
    lines += cost_section(records)  # bench/report_cost.py: cost in reference units, speed-ups
    lines += published.published_section(df, records)  # per-scene papers' numbers, Kendall tau
    lines += _papers_lines()
    lines += _invalid_lines(problems)
    out.write_text("\n".join(lines))
    return out, df, problems


class ReportCallback:
    """Hydra callback: write the report when a multirun ends and print its path."""

    def __init__(self, name: str, out_dir: str = "reports", extra_sections=None, at_times=None):
        self.name, self.out_dir = name, out_dir
        self.extra_sections = list(extra_sections or [])
        self.at_times = [float(t) for t in at_times] if at_times else None

    def on_multirun_end(self, config, **kwargs) -> None:
        out = Path(self.out_dir) / f"{self.name}.md"
        path, df, _ = write_report(
            Path(config.results_dir),
            out,
            title=self.name,
            extra_sections=[Path(p) for p in self.extra_sections],
            at_times=self.at_times,
        )
        n_failed = int((df.status != STATUS_OK).sum()) if not df.empty else 0
        print(f"[nvs-report] {len(df)} cells, {n_failed} failed -> report: {path}")

    # Hydra calls these too; nothing to do.
    def on_run_start(self, config, **kwargs): ...
    def on_run_end(self, config, **kwargs): ...
    def on_multirun_start(self, config, **kwargs): ...
    def on_job_start(self, config, **kwargs): ...
    def on_job_end(self, config, job_return, **kwargs): ...


def main(argv=None) -> int:
    """``nvs-report``: 0, 1 (``--strict`` and a failed, invalid or missing cell) or 2 (a misused
    argument, refused in one line before anything is read or written)."""
    from nvsbench.bench import config_schema as S
    from nvsbench.bench.entry import ArgParser, refuse

    ap = ArgParser(prog="nvs-report", description=__doc__.splitlines()[0])
    ap.add_argument(
        "results_dir", type=Path, help="folder with result records (searched recursively)"
    )
    ap.add_argument(
        "-o", "--out", type=Path, default=None, help="report path (default reports/<dir name>.md)"
    )
    ap.add_argument("--title", default=None)
    ap.add_argument(
        "--section",
        action="append",
        type=Path,
        default=[],
        help="a markdown file to include (e.g. the nvs-perf section); repeatable",
    )
    ap.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 if any cell failed, a record is invalid, or cells are missing",
    )
    ap.add_argument(
        "--expect-cells",
        type=int,
        default=None,
        help="with --strict: the number of cells the sweep should have produced",
    )
    ap.add_argument(
        "--at-time",
        default=None,
        help="comma-separated training seconds, e.g. 10,30,100: a 'PSNR at T s' table per scene",
    )
    a = ap.parse_args(argv)
    out = a.out or Path("reports") / f"{a.results_dir.resolve().name}.md"
    try:
        try:
            at_times = [float(t) for t in a.at_time.split(",")] if a.at_time else None
        except ValueError:
            at_times = []
        if at_times is not None and not (at_times and all(t > 0 for t in at_times)):
            raise S.ConfigError("--at-time", a.at_time, "give positive seconds like 10,30,100")
        if not a.results_dir.is_dir():
            raise S.ConfigError("results_dir", a.results_dir, "not a folder of results")
        S.integer(0, null=True).check("--expect-cells", a.expect_cells)
        for sec in a.section:
            if not sec.is_file():
                raise S.ConfigError("--section", sec, "no such file (a markdown section)")
        S.writable_file("--out", out)
    except S.ConfigError as e:
        return refuse("nvs-report", e)
    path, df, problems = write_report(a.results_dir, out, a.title, a.section, at_times)
    n_failed = int((df.status != STATUS_OK).sum()) if not df.empty else 0
    print(f"[nvs-report] {len(df)} cells, {n_failed} failed -> report: {path}")
    if a.strict:
        bad = []
        if n_failed:
            bad.append(
                f"{n_failed} failed cell(s): "
                + "; ".join(
                    f"{r.field}/{r.integrator}: {r.error}"
                    for r in df[df.status != STATUS_OK].itertuples()
                )
            )
        if problems:
            bad.append(f"{len(problems)} invalid record(s)")
        if a.expect_cells is not None and len(df) < a.expect_cells:
            bad.append(f"{len(df)} cells present, {a.expect_cells} expected")
        if bad:
            print("nvs-report --strict: " + " | ".join(bad), file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
