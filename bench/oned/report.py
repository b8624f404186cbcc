"""``nvs-oned``'s report: ``oned.csv``, ``oned_floor.csv``, the markdown ``oned.md`` (its
sections, one function each, and the findings of :mod:`nvsbench.bench.oned.findings`) and the
figures, from the tidy tables of :mod:`nvsbench.bench.oned.study`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import torch

from nvsbench.bench.oned.findings import floor_findings, gap_term_finding, gradient_findings
from nvsbench.bench.oned.study import build_integrator, headline, integrator_config
from nvsbench.methods.integrators.inversion import SIGMA_FLOOR

P_OF_T_POINTS = 4000  # grid of the p(t) curves in the figure (plot resolution only)
PLOT_FLOOR = 1e-17  # errors are clipped to this on log axes (float64 rounding level)


def _fmt(mean: float, std: float) -> str:
    return f"{mean:.2e}" if np.isnan(std) else f"{mean:.2e} ± {std:.1e}"


def _table(h: pd.DataFrame, scene: str, ns, order) -> str:
    sub = h[h["scene"] == scene]
    head = "| estimator | " + " | ".join(f"N={n}" for n in ns) + " |"
    lines = [head, "|" + "---|" * (len(ns) + 1)]
    for est in order:
        cells = []
        for n in ns:
            r = sub[(sub["estimator"] == est) & (sub["n"] == n)]
            cells.append(_fmt(float(r["mean"].iloc[0]), float(r["std"].iloc[0])) if len(r) else "")
        lines.append(f"| {est} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _figures(df: pd.DataFrame, cfg, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nvsbench.methods.fields.volume1d import Volume1DField
    from nvsbench.scenes.volumes1d import p_of_t

    order = list(cfg.estimators.keys())
    colours = {e: plt.cm.tab10(i) for i, e in enumerate(order)}
    names = []
    for metric, fname, label in (
        ("abs_error", "oned_error.png", "|C - C_exact| (mean RGB)"),
        ("grad_error", "oned_grad_error.png", "||J - J_exact|| / ||J_exact||"),
    ):
        h = headline(df, metric)
        fig, axes = plt.subplots(
            1, len(cfg.scenes), figsize=(5 * len(cfg.scenes), 4), squeeze=False
        )
        for ax, scene in zip(axes[0], cfg.scenes, strict=True):
            for est in order:
                r = h[(h["scene"] == scene) & (h["estimator"] == est)].sort_values("n")
                if not len(r):
                    continue
                y = r["mean"].to_numpy().clip(PLOT_FLOOR)
                ax.loglog(r["n"], y, "o-", ms=3, color=colours[est], label=est)
                seeds = df[
                    (df["mode"] == "train") & (df["scene"] == scene) & (df["estimator"] == est)
                ]
                if len(seeds):  # spread over seeds as the 16-84 % band (log-scale friendly)
                    q = seeds.groupby("n")[metric].quantile([0.16, 0.84]).unstack()
                    ax.fill_between(
                        q.index,
                        q[0.16].clip(PLOT_FLOOR),
                        q[0.84].clip(PLOT_FLOOR),
                        color=colours[est],
                        alpha=0.15,
                    )
            ax.set_title(str(scene))
            ax.set_xlabel("colour evaluations per ray N")
            ax.set_ylabel(label)
            ax.grid(True, which="both", alpha=0.3)
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=110)
        plt.close(fig)
        names.append(fname)

    n_fig = int(cfg.figure_n)
    fig, axes = plt.subplots(
        2,
        len(cfg.scenes),
        figsize=(5 * len(cfg.scenes), 5.5),
        squeeze=False,
        sharex="col",
        gridspec_kw={"height_ratios": [2, 1.4]},
    )
    for col, scene in enumerate(cfg.scenes):
        ax, rug = axes[0][col], axes[1][col]
        field = Volume1DField(profile=str(scene))
        rays, near, far = field.canonical_rays(1)
        with torch.no_grad():
            t = torch.linspace(field.near, field.far, P_OF_T_POINTS, dtype=torch.float64)
            p = p_of_t(field.t_knots, field.sigma, t).numpy()
        ax.plot(t.numpy(), p, "k-", lw=1)
        ax.set_title(f"{scene}: p(t) = σ(t)T(t)")
        ax.set_ylabel("p(t)")
        for i, est in enumerate(order):
            integrator = build_integrator(cfg.estimators[est], n_fig)
            with torch.no_grad():
                o = integrator.render(field, rays, near, far, train=False)
            ts = o.extras["t"][0].cpu().numpy()
            rug.plot(ts, np.full_like(ts, i), "|", ms=10, mew=1.2, color=colours[est])
        rug.set_yticks(range(len(order)))
        rug.set_yticklabels(order if col == 0 else [""] * len(order), fontsize=7)
        rug.set_ylim(len(order) - 0.5, -0.5)
        rug.set_xlabel(f"t  (sample positions at N={n_fig}, train=False)")
        rug.grid(True, axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "oned_p_of_t.png", dpi=110)
    plt.close(fig)
    names.append("oned_p_of_t.png")
    return names


def _grad_summary(h: pd.DataFrame, scenes, ns, order) -> str:
    """Density-gradient error, every estimator × (scene, N) in one table."""
    cols = [(str(sc), int(n)) for sc in scenes for n in ns]
    lines = [
        "| estimator | " + " | ".join(f"{sc} N={n}" for sc, n in cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for est in order:
        cells = []
        for sc, n in cols:
            r = h[(h["scene"] == sc) & (h["estimator"] == est) & (h["n"] == n)]
            cells.append(f"{float(r['mean'].iloc[0]):.3g}" if len(r) else "")
        lines.append(f"| {est} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def floor_table(fdf: pd.DataFrame) -> str:
    """The SIGMA_FLOOR table: density-gradient error (mean ± std over train seeds) per floor."""
    train = fdf[fdf["mode"] == "train"]
    ns = sorted(set(int(n) for n in train["n"]))
    lines = ["| estimator | SIGMA_FLOOR | " + " | ".join(f"N={n}" for n in ns) + " |"]
    lines.append("|---|---|" + "---|" * len(ns))
    keys = train[["estimator", "floor"]].drop_duplicates().itertuples(index=False)
    for est, floor in keys:
        sel = train[(train["estimator"] == est)]
        sel = sel[sel["floor"].isna()] if np.isnan(floor) else sel[sel["floor"] == floor]
        g = sel.groupby("n")["grad_error"].agg(["mean", "std"])
        cells = [_fmt(float(g.loc[n, "mean"]), float(g.loc[n, "std"])) for n in ns]
        label = "— (no IFT)" if np.isnan(floor) else f"{floor:g}"
        lines.append(f"| {est} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _intro_lines(cfg, out: Path, seconds: float | None) -> list[str]:
    """Title, command, what is measured, and each estimator's budget rule."""
    lines = ["# 1D integrator study: fog, wall, glass", ""]
    lines += [
        "Command: `nvs-oned "
        + f"out={out.as_posix()}`"
        + (
            f" ({seconds:.1f} s, {torch.get_num_threads()} torch thread(s))."
            if seconds is not None
            else "."
        ),
        "",
        "One ray through each 1D volume (density and colour piecewise linear between knots,",
        "float64). Ground truth is the closed-form colour C = ∫σTc dt and its Jacobian",
        "J = ∂C/∂σ_k with respect to the density knot values. `abs_error` = mean over RGB of",
        "|C_est − C_exact|; `grad_error` = ‖J_est − J_exact‖_F / ‖J_exact‖_F, and",
        "`grad_error_rgb` the same for the Jacobian with respect to the colour knots.",
        f"Stochastic estimators: mean ± std over {int(cfg.seeds)} seeds with training jitter",
        "(train=True; figures: line = mean, band = 16–84 % of seeds); deterministic ones",
        "(ours_trapezoid): one value. Eval-mode (train=False)",
        "values of every estimator are in oned.csv (mode=eval).",
        "",
        "Budgets (N = colour evaluations per ray; density-only samples in oned.csv):",
    ]
    for est, spec in cfg.estimators.items():
        kw = {k: v for k, v in integrator_config(spec, 16).items() if k != "_target_"}
        extra = " + the analytic ΔJ (reference, below)" if spec.get("gap_correction") else ""
        lines.append(
            f"- **{est}**: `configs/integrator/{spec.integrator}.yaml` with "
            f"n_color=N; at N=16: `{kw}`{extra}"
        )
    return lines


def _evals_lines(df: pd.DataFrame, ns, order) -> list[str]:
    """Density and colour evaluations per ray of each estimator (first scene, train mode)."""
    lines = [
        "",
        "Evaluations per ray (train=True; density includes the density of every colour call):",
        "",
        "| estimator | " + " | ".join(f"N={n} density / colour" for n in ns) + " |",
        "|---|" + "---|" * len(ns),
    ]
    first = df[df["scene"] == df["scene"].iloc[0]]
    for est in order:
        cells = []
        for n in ns:
            r = first[(first["estimator"] == est) & (first["n"] == n)]
            r = r[r["mode"] == "train"] if (r["mode"] == "train").any() else r
            cells.append(
                f"{r['density_evals'].iloc[0]:g} / {r['color_evals'].iloc[0]:g}" if len(r) else ""
            )
        lines.append(f"| {est} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "- quadrature / hierarchical / ours_hierarchical evaluate density and colour together;",
        "  ours_trapezoid / ours_unbiased use the field's exact optical depth (closed-form",
        "  inversion) and one density evaluation per sample for the implicit-function gradient;",
        "  ours_mis takes σ from its colour evaluations (no IFT), so only N.",
        "",
    ]
    return lines


def _gradient_lines(h_grad: pd.DataFrame, cfg, ns, order) -> list[str]:
    """The missing term of the pointwise gradient (a reference to its derivation), the
    density-gradient error table and what it shows."""
    lines = [
        "## The missing term: density gradients across empty space",
        "",
        "Where σ ≡ 0 between matter the opacity-inversion estimators' pointwise gradient misses",
        "a term ΔJ whatever N; ΔJ and `ours_mis`, which estimates it, are derived in the module",
        "docstring of `methods/integrators/ours_mis.py`. The row `ours_unbiased_dj` is",
        "ours_unbiased's Jacobian plus the analytic ΔJ of the profile's known gaps",
        "(`bench.oned.gap_correction`; a 3D field declares no gaps, so it is a 1D reference).",
        "",
        "Density-gradient error ‖J_est − J_exact‖_F / ‖J_exact‖_F (mean over seeds in train",
        "mode; ours_trapezoid: its one deterministic value):",
        "",
        _grad_summary(h_grad, cfg.scenes, ns, order),
        "",
    ]
    lines += gradient_findings(h_grad, cfg.scenes, ns, order) + [""]
    return lines + gap_term_finding(h_grad, cfg.scenes, ns)


def _floor_lines(cfg, floor_df: pd.DataFrame) -> list[str]:
    """The SIGMA_FLOOR section: the profile, the table per floor and what it shows."""
    from nvsbench.scenes.volumes1d import load_profile

    fs = cfg.floor_study
    p = load_profile(str(fs.scene))
    haze = min(float(v) for v in p.sigma)
    lines = [
        "## SIGMA_FLOOR",
        "",
        f"Profile `{fs.scene}`: t = {list(p.t)},",
        f"σ = {list(p.sigma)} (the wall behind a haze of σ = {haze:g} instead of empty",
        "space). In the limit of many samples the estimator is unbiased here for every",
        "floor at or below the haze density, and biased for larger floors. Density-gradient",
        f"error, mean ± std over {int(fs.seeds)} seeds (train mode), `oned_floor.csv`:",
        "",
        floor_table(floor_df),
        "",
    ]
    return lines + floor_findings(floor_df, max(int(n) for n in cfg.table_n))


def _scene_lines(cfg, h_err, h_grad, h_grad_rgb, ns, all_ns, order) -> list[str]:
    """Per profile: its knots and the colour / density / colour-knot error tables at the
    summary budgets; then the colour error of every profile at every N."""
    from nvsbench.scenes.volumes1d import load_profile

    lines = []
    for scene in cfg.scenes:
        p = load_profile(str(scene))
        lines += [f"## {scene}", "", f"Knots t = {list(p.t)}, σ = {list(p.sigma)}.", ""]
        lines += ["Colour error:", "", _table(h_err, str(scene), ns, order), ""]
        lines += ["Gradient error (density knots):", "", _table(h_grad, str(scene), ns, order), ""]
        lines += [
            "Gradient error (colour knots):",
            "",
            _table(h_grad_rgb, str(scene), ns, order),
            "",
        ]
    lines += ["## Colour error at every N", ""]
    for scene in cfg.scenes:
        lines += [f"### {scene}", "", _table(h_err, str(scene), all_ns, order), ""]
    return lines


def _ratio_lines(h_err: pd.DataFrame, cfg, all_ns, order) -> list[str]:
    """Quadrature's colour error over each opacity-inversion estimator's, at N ≤ 16."""
    quad = h_err[h_err["estimator"] == "quadrature"].set_index(["scene", "n"])["mean"]
    ours = [e for e in order if e in ("ours_trapezoid", "ours_unbiased")]
    if not (len(quad) and ours):
        return []
    lines = [
        "## Accuracy ratio: quadrature error / opacity-inversion error",
        "",
        "| scene | N | " + " | ".join(ours) + " |",
        "|---|---|" + "---|" * len(ours),
    ]
    for scene in cfg.scenes:
        for n in all_ns:
            if n > 16 or (scene, n) not in quad.index:
                continue
            cells = []
            for e in ours:
                r = h_err[(h_err["scene"] == scene) & (h_err["estimator"] == e) & (h_err["n"] == n)]
                cells.append(
                    f"{quad[(scene, n)] / max(float(r['mean'].iloc[0]), 1e-300):.1f}×"
                    if len(r)
                    else ""
                )
            lines.append(f"| {scene} | {n} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def _notes_lines(figures: list[str]) -> list[str]:
    """Notes on the pointwise gradient and SIGMA_FLOOR, then the figures."""
    lines = [
        "## Notes",
        "",
        "- The opacity-inversion gradient is the pointwise (reparameterization) derivative of the",
        "  estimator. Where the quantile function O^{-1}(y) jumps — across empty space between",
        "  two surfaces (glass → wall), or where density starts from zero (the knots that bound",
        "  the empty stretch before the wall) — moving the jump changes the colour by a boundary",
        "  term that no pointwise derivative sees, so those knots' gradients differ from the",
        "  exact ones whatever N. Quadrature-type estimators see that density directly.",
        "- Positions carry ∂t/∂Φ = −(∂Λ/∂Φ − ∂τ/∂Φ)/σ; below σ = SIGMA_FLOOR = "
        f"{SIGMA_FLOOR:g} the 1/σ",
        "  is replaced by σ/SIGMA_FLOOR² (`methods.integrators.inversion`), so a sample where",
        "  density vanishes does not move. ours_mis's positions carry no gradient at all.",
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{f}]({f})" for f in figures]
    lines.append("")
    return lines


def write_report(
    df: pd.DataFrame,
    cfg,
    out: str | Path,
    *,
    seconds: float | None = None,
    floor_df: pd.DataFrame | None = None,
) -> Path:
    """Write ``oned.csv``, ``oned.md`` and the figures into ``out`` (and ``oned_floor.csv`` with
    the SIGMA_FLOOR table when ``floor_df`` is given); return the md path. The markdown is the
    ``_*_lines`` sections in order; a new section is one more function appended to ``lines``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "oned.csv", index=False)
    if floor_df is not None:
        floor_df.to_csv(out / "oned_floor.csv", index=False)
    figures = _figures(df, cfg, out)
    order = list(cfg.estimators.keys())
    h_err, h_grad = headline(df, "abs_error"), headline(df, "grad_error")
    h_grad_rgb = headline(df, "grad_error_rgb")
    ns = [int(n) for n in cfg.table_n if int(n) in set(df["n"])]
    all_ns = sorted(set(int(n) for n in df["n"]))
    lines = _intro_lines(cfg, out, seconds)
    lines += _evals_lines(df, ns, order)
    lines += _gradient_lines(h_grad, cfg, ns, order)
    if floor_df is not None:
        lines += _floor_lines(cfg, floor_df)
    lines += _scene_lines(cfg, h_err, h_grad, h_grad_rgb, ns, all_ns, order)
    lines += _ratio_lines(h_err, cfg, all_ns, order)
    lines += _notes_lines(figures)
    md = out / "oned.md"
    md.write_text("\n".join(lines))
    return md


__all__ = ["write_report", "floor_table"]
