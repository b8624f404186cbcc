"""``nvs-report RESULTS_DIR -o reports/NAME.md``: result records -> markdown tables and figures.

Reads records only (never trains). Writes ``NAME.md`` and its figures in ``NAME_files/``:
per-scene field × integrator tables (PSNR, SSIM, train s, render ms per image, colour and
density evaluations per ray, status), a PSNR-vs-train-time scatter, a PSNR-vs-colour-samples
plot, an image grid (ground truth and every cell on the same test views), the seed-table
comparison, and the papers' published numbers for context. ``--strict`` exits non-zero when a
cell failed, a record is invalid, or fewer cells than ``--expect-cells`` are present.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from nvsbench.bench import published
from nvsbench.bench.results import STATUS_OK, find_records

# Published numbers, for context only: their scenes, resolutions and budgets differ from ours.
# They live beside the fields' configs, in configs/published/ (bench/published.py reads them):
# the seed study's own numbers, and each paper's mean on NeRF-synthetic (800x800, 8 scenes).
SEED_PUBLISHED = published.seed_published()
PAPERS_PUBLISHED = published.papers_published()
GRID_VIEWS = 3  # test views shown per cell in the image grid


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


def pivot_table(df: pd.DataFrame, value: str) -> str:
    p = df.pivot_table(index="field", columns="integrator", values=value, aggfunc="mean")
    return p.reset_index().to_markdown(index=False, floatfmt=".2f")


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


def image_grid(df: pd.DataFrame, path: Path, n_views: int = GRID_VIEWS) -> bool:
    """Ground truth (first row) and each successful cell's renders on the same test views."""
    from PIL import Image, ImageDraw

    ok = df[df.status == STATUS_OK].sort_values(["field", "integrator"])
    if ok.empty:
        return False
    first = Path(ok.iloc[0].dir) / "renders"
    gts = sorted(first.glob("gt_*.png"))[:n_views]
    if not gts:
        return False
    tiles = [("ground truth", [Image.open(p).convert("RGB") for p in gts])]
    for _, row in ok.iterrows():
        d = Path(row.dir) / "renders"
        imgs = [d / p.name.replace("gt_", "render_") for p in gts]
        if all(p.exists() for p in imgs):
            tiles.append(
                (f"{row.field} / {row.integrator}", [Image.open(p).convert("RGB") for p in imgs])
            )
    w, h = tiles[0][1][0].size
    scale = max(1, 96 // max(w, h))
    w, h = w * scale, h * scale
    label_w = 150
    canvas = Image.new("RGB", (label_w + w * len(gts), h * len(tiles)), "white")
    draw = ImageDraw.Draw(canvas)
    for r, (label, imgs) in enumerate(tiles):
        draw.text((4, r * h + h // 2 - 5), label, fill="black")
        for c, img in enumerate(imgs):
            canvas.paste(img.resize((w, h), Image.NEAREST), (label_w + c * w, r * h))
    canvas.save(path)
    return True


def provenance(records: list[dict]) -> str:
    commits = sorted({(r.get("git") or {}).get("commit") or "unknown" for r in records})
    dirty = any((r.get("git") or {}).get("dirty") for r in records)
    devices = sorted({(r.get("machine") or {}).get("device", "?") for r in records})
    procs = sorted({(r.get("machine") or {}).get("processor", "?") for r in records})
    threads = sorted({str((r.get("machine") or {}).get("torch_threads", "?")) for r in records})
    protos = sorted(
        {(r.get("protocol") or {}).get("name", "?") for r in records if r["status"] == STATUS_OK}
    )
    v = records[0].get("versions", {}) if records else {}
    lines = [
        f"- protocol: {', '.join(protos)}",
        f"- commit: {', '.join(c[:12] for c in commits)}"
        + (" (uncommitted changes)" if dirty else ""),
        f"- device: {', '.join(devices)}; processor: {', '.join(procs)}; torch threads: "
        f"{', '.join(threads)}",
        "- versions: " + ", ".join(f"{k} {val}" for k, val in v.items() if val),
    ]
    return "\n".join(lines)


def seed_table(df: pd.DataFrame) -> str | None:
    present = df[df.field.isin(SEED_PUBLISHED) & (df.status == STATUS_OK)]
    if present.empty:
        return None
    rows = []
    for (f, integ), g in present.groupby(["field", "integrator"]):
        label, pub = SEED_PUBLISHED[f]
        rows.append(
            {
                "model": label,
                "field": f,
                "integrator": integ,
                "ours PSNR": g.psnr.mean(),
                "seed published PSNR": pub,
            }
        )
    return _md(pd.DataFrame(rows))


def papers_table() -> str:
    rows = [
        {"field": f, "paper": p, "PSNR": psnr, "SSIM": "" if s is None else f"{s:.3f}"}
        for f, p, psnr, s in PAPERS_PUBLISHED
    ]
    return _md(pd.DataFrame(rows))


def write_report(
    results_dir: Path, out: Path, title: str | None = None, extra_sections: list[Path] | None = None
) -> tuple[Path, pd.DataFrame, list[str]]:
    results_dir, out = Path(results_dir), Path(out)
    df, records, problems = load_frame(results_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig_dir = out.parent / f"{out.stem}_files"
    fig_dir.mkdir(exist_ok=True)
    name = title or out.stem
    lines = [f"# Benchmark report: {name}", ""]
    if df.empty:
        lines += ["No result records found.", ""]
    else:
        n_ok = int((df.status == STATUS_OK).sum())
        lines += [
            f"{len(df)} cells ({n_ok} ok, {len(df) - n_ok} failed) from result records.",
            "",
            "## Provenance",
            "",
            provenance(records),
            "",
        ]
        for scene, g in df.groupby("scene"):
            lines += [f"## Scene `{scene}`", "", scene_table(g), ""]
            ok = g[g.status == STATUS_OK]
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
                lines += ["PSNR, field × integrator:", "", pivot_table(ok, "psnr"), ""]
            if not ok.empty:
                tag = str(scene).replace("/", "_")
                p1, p2 = fig_dir / f"{tag}_psnr_vs_time.png", fig_dir / f"{tag}_psnr_vs_samples.png"
                plot_psnr_vs_time(ok, p1)
                plot_psnr_vs_samples(ok, p2)
                lines += [
                    f"![PSNR vs train time]({_rel(p1, out.parent)})",
                    f"![PSNR vs colour samples]({_rel(p2, out.parent)})",
                    "",
                ]
                p3 = fig_dir / f"{tag}_grid.png"
                if image_grid(g, p3):
                    lines += [
                        "Test views: ground truth (top row), then each cell.",
                        "",
                        f"![image grid]({_rel(p3, out.parent)})",
                        "",
                    ]
        failed = df[df.status != STATUS_OK]
        if not failed.empty:
            lines += [
                "## Failed cells",
                "",
                _md(failed[["scene", "field", "integrator", "error"]]),
                "",
            ]
        st = seed_table(df)
        if st:
            lines += [
                "## The seed's linear + square study",
                "",
                "The seed's published numbers come from its own scenes and protocol; "
                "our scenes (generated Lego-like meshes, 64×64, white background) differ, "
                "so compare orderings, not values.",
                "",
                st,
                "",
            ]
    for sec in extra_sections or []:
        if Path(sec).exists():
            lines += [Path(sec).read_text().strip(), ""]
    lines += published.published_section(df, records)  # per-scene papers' numbers, Kendall tau
    lines += [
        "## Published numbers for context",
        "",
        "Mean test PSNR / SSIM on NeRF-synthetic (800×800, 8 scenes, paper-scale GPU "
        "training) as each paper reports them; our scenes, resolution and budgets differ.",
        "",
        papers_table(),
        "",
    ]
    if problems:
        lines += ["## Invalid records (ignored)", ""] + [f"- {p}" for p in problems] + [""]
    out.write_text("\n".join(lines))
    return out, df, problems


class ReportCallback:
    """Hydra callback: write the report when a multirun ends and print its path."""

    def __init__(self, name: str, out_dir: str = "reports", extra_sections=None):
        self.name, self.out_dir = name, out_dir
        self.extra_sections = list(extra_sections or [])

    def on_multirun_end(self, config, **kwargs) -> None:
        out = Path(self.out_dir) / f"{self.name}.md"
        path, df, _ = write_report(
            Path(config.results_dir),
            out,
            title=self.name,
            extra_sections=[Path(p) for p in self.extra_sections],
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
    ap = argparse.ArgumentParser(prog="nvs-report", description=__doc__.splitlines()[0])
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
    a = ap.parse_args(argv)
    if not a.results_dir.is_dir():
        print(f"nvs-report: {a.results_dir} is not a folder of results", file=sys.stderr)
        return 2
    out = a.out or Path("reports") / f"{a.results_dir.resolve().name}.md"
    path, df, problems = write_report(a.results_dir, out, a.title, a.section)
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
