"""``nvs-oned``: the 1D integrator study on fog / wall / glass (docs/design.md §1, §5, §8).

    nvs-oned out=reports                      # reports/oned.csv, oned.md, oned_*.png
    nvs-oned out=DIR n_values=[8,32] seeds=5

For each profile (``configs/volume1d``), each estimator (``configs/oned.yaml``: an integrator
config from ``configs/integrator`` plus the rule that maps the colour-evaluation budget N to its
kwargs) and each N, the very integrator the 3D matrix uses renders the one ray of
:class:`methods.fields.volume1d.Volume1DField` in float64 and is compared with the exact
(closed-form) colour and with the exact Jacobian ∂C/∂σ_k of the colour with respect to the
density knot values:

* ``abs_error`` = mean over R, G, B of |C_est - C_exact|;
* ``grad_error`` = ||J_est - J_exact||_F / ||J_exact||_F with J = ∂C_rgb/∂σ_k ``[3, K]``;
  ``grad_error_rgb`` the same for ∂C_rgb/∂c_k ``[3, K, 3]`` (the colour knots).

Deterministic renders (``train=False``) give one row with ``mode=eval, seed=-1``; estimators that
are stochastic under ``train=True`` also give one row per seed with ``mode=train``.
:func:`run_study` returns the tidy DataFrame; :func:`write_report` writes the CSV, the markdown
report and the figures.
"""

from __future__ import annotations

import time
from pathlib import Path

import hydra
import numpy as np
import pandas as pd
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from nvsbench.configs import CONFIG_DIR

CONFIG_PATH = str(CONFIG_DIR)
P_OF_T_POINTS = 4000  # grid of the p(t) curves in the figure (plot resolution only)
PLOT_FLOOR = 1e-17  # errors are clipped to this on log axes (float64 rounding level)


# The report's section on the bias of the pointwise density gradient (issue 12).
MISSING_TERM = [
    "## The missing term: density gradients across empty space",
    "",
    "The opacity-inversion estimators differentiate C = ∫_0^{y_max} c(O⁻¹(y)) dy pointwise",
    "(positions carry the implicit-function gradient). Where σ ≡ 0 on a gap (a, b), O⁻¹ jumps",
    "from a to b at the level O(a), and moving the jump changes C by a term that no pointwise",
    "derivative contains, whatever N. Per density knot k with hat function φ_k the missing part",
    "of J_k = ∂C/∂σ_k is (`bench.oned.gap_correction`)",
    "",
    "    ΔJ_k = Σ_gaps [ T(a) ∫_a^b (c(t) − c(b)) φ_k(t) dt + (c(a) − c(b)) T(a) ∂Λ(a)/∂σ_k ]",
    "",
    "(a trailing gap ends at the last knot, whose colour is c(b)). The first term is density",
    "added inside the gap absorbing light of the gap's colour, where no quantile sample ever",
    "lands; the second is the jump level O(a) moving with the density in front of the gap, so",
    "it reaches knots far in front of a gap (on glass the first slab's own knots get ≈ 0). The",
    "row `ours_unbiased_dj` is ours_unbiased's Jacobian plus this analytic ΔJ: it converges",
    "(wall 1.1e-3 and glass 5e-8 at N = 10⁴; the wall's residual falls as N^-1/2 from the",
    "1/σ singularity where its front ramp starts at σ = 0), so ΔJ is all that is missing.",
    "ΔJ needs the gaps, which a 3D field does not declare.",
    "",
    "`ours_mis` (`methods/integrators/ours_mis.py`) estimates the density path of the gradient",
    "as a t-integral instead: ∇C = ∫ p ∇c dt + ∫ c ∇p dt with p = σT and",
    "∇p = T(∇σ − σ∇Λ(t)). The first term is ours_unbiased's colour gradient at detached",
    "positions; the second takes the n_q = N − M opacity-quantile samples (density p/y_max)",
    "and M = N/4 samples stratified uniformly in t (density 1/L), all detached, with the",
    "balance heuristic N q(t) = n_q p(t)/y_max + M/L:",
    "",
    "    ∫ c ∇p dt ≈ Σ_s (c_s − b) ∇p_s / (N q(t_s)) + b ∇y_max,   b = sg(C / y_max),",
    "",
    "unbiased (∫ ∇p dt = ∇y_max) with weights bounded by L/M. The returned colour is",
    "sg(C_val) + (S − sg(S)) with C_val the stratified opacity-quantile estimate on the n_q",
    "samples, so its value is ours_unbiased's with n_samples = N − M and the same random",
    "numbers (in evaluation without gradients all N samples are quantiles: exactly",
    "ours_unbiased). `ours_mis_half` is the same with M = N/2.",
    "",
]

# What the SIGMA_FLOOR table decided (issue 12, item 2).
FLOOR_VERDICT = [
    "Verdict: at the budgets that train (N ≤ 128) every floor gives the same biased gradient",
    "(about 1.37: a haze of opacity 2e-4 is sampled by N·2e-4 < 1 of the quantiles), and",
    "without the damping the estimator's heavy tail shows at N = 1024 (std 2.2) before it",
    "converges (0.25 at N = 10⁴). The floor is not what makes the gradient wrong at practical N,",
    "and removing it does not make it right. SIGMA_FLOOR therefore stays 1e-3, the default of",
    "every existing integrator (it bounds |∂t/∂Λ| by 1e3, which keeps float32 training steps",
    "finite where a sample sits on the edge of empty space), so no existing number changes;",
    "it is now a constructor argument (`sigma_floor`) of the opacity-inversion integrators, which",
    "this table varies. ours_mis's positions carry no IFT gradient, so the floor does not",
    "enter it, and it is the row that converges here as on wall.",
    "",
]


def integrator_kwargs(spec, n: int) -> dict:
    """Constructor kwargs an estimator adds at budget ``n`` on top of its integrator config
    (whose ``n_color`` is set to ``n``): ``density`` -> ``n_density``, and fixed ``kwargs``."""
    kw = {}
    if spec.get("density") is not None:
        d = spec.density
        kw["n_density"] = int(max(int(d.get("min", 2)), round(float(d.get("per_sample", 1.0)) * n)))
    extra = spec.get("kwargs", None)
    if extra is not None:
        kw.update(
            OmegaConf.to_container(extra, resolve=True)
            if OmegaConf.is_config(extra)
            else dict(extra)
        )
    return kw


def integrator_config(spec, n: int):
    """``configs/integrator/<spec.integrator>.yaml`` with ``n_color = n``, resolved."""
    path = CONFIG_DIR / "integrator" / f"{spec.integrator}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in (CONFIG_DIR / "integrator").glob("*.yaml"))
        raise FileNotFoundError(f"no integrator config {spec.integrator!r}; choices: {known}")
    cfg = OmegaConf.load(path)
    cfg.n_color = int(n)
    impl = OmegaConf.to_container(cfg.impl, resolve=True)
    impl.update(integrator_kwargs(spec, n))
    return impl


def build_integrator(spec, n: int):
    """The integrator of an estimator at colour-evaluation budget ``n``."""
    return instantiate(integrator_config(spec, n))


def gap_correction(t_knots: torch.Tensor, sigma: torch.Tensor, rgb: torch.Tensor) -> np.ndarray:
    """ΔJ ``[3, K]``: what the pointwise (reparameterized) derivative of an opacity-quantile
    estimator misses of ∂C/∂σ_k as N → ∞, for a profile whose gaps (maximal runs of segments with
    σ = 0 at both knots) are known exactly (reports/oned.md, "The missing term"):

        ΔJ_k = Σ_gaps (a, b) [ T(a) ∫_a^b (c(t) - c(b)) φ_k(t) dt + (c(a) - c(b)) T(a) ∂Λ(a)/∂σ_k ]

    with φ_k the hat function of knot k (σ is linear in its knots). A trailing gap ends at the
    last knot, whose colour is c(b). On a segment of length h with colours c_j, c_{j+1} the
    integral is closed form: ∫_0^1 (c(u) - c_b)(1 - u) h du = h [(c_j - c_b)/3 + (c_{j+1} - c_b)/6]
    for the hat of knot j, and the mirror image for knot j + 1.

    Args:
        t_knots: ``[K]``; sigma: ``[K]`` (σ_k ≥ 0); rgb: ``[K, 3]``.
    """
    t = t_knots.detach().double()
    s = sigma.detach().double()
    c = rgb.detach().double()
    h_seg = t[1:] - t[:-1]
    lam = torch.cat([s.new_zeros(1), torch.cumsum(0.5 * (s[1:] + s[:-1]) * h_seg, 0)])
    zero_seg = ((s[:-1] == 0) & (s[1:] == 0)).tolist()
    dj = torch.zeros(3, len(t), dtype=torch.float64)
    j = 0
    while j < len(zero_seg):
        if not zero_seg[j]:
            j += 1
            continue
        i0 = j
        while j < len(zero_seg) and zero_seg[j]:
            j += 1
        i1 = j  # the gap is [t[i0], t[i1]]
        t_a, c_b = torch.exp(-lam[i0]), c[i1]
        # ∂Λ(t_i0)/∂σ_k: Λ(t_i0) = Σ_{m < i0} (σ_m + σ_{m+1}) h_m / 2 (trapezoid, exact).
        dlam_a = torch.zeros_like(s)
        dlam_a[:i0] += 0.5 * h_seg[:i0]
        dlam_a[1 : i0 + 1] += 0.5 * h_seg[:i0]
        for m in range(i0, i1):
            lo, hi = c[m] - c_b, c[m + 1] - c_b
            dj[:, m] += t_a * h_seg[m] * (lo / 3.0 + hi / 6.0)
            dj[:, m + 1] += t_a * h_seg[m] * (lo / 6.0 + hi / 3.0)
        dj += ((c[i0] - c_b) * t_a)[:, None] * dlam_a[None, :]
    return dj.numpy()


def _jacobians(rgb: torch.Tensor, params: list) -> list[np.ndarray]:
    """∂rgb/∂p ``[3, *p.shape]`` for each p (zeros where rgb does not depend on p)."""
    rows = [[] for _ in params]
    for c in range(3):
        grads = torch.autograd.grad(rgb[c], params, retain_graph=True, allow_unused=True)
        for i, (p, g) in enumerate(zip(params, grads, strict=True)):
            rows[i].append(torch.zeros_like(p) if g is None else g)
    return [torch.stack(r).detach().cpu().numpy() for r in rows]


def _rel(j: np.ndarray, j_exact: np.ndarray) -> float:
    return float(np.linalg.norm(j - j_exact) / np.linalg.norm(j_exact))


def _reference(field):
    """``(exact C [3] numpy, [J_σ [3, K], J_c [3, K, 3]])`` of a 1D field, closed form."""
    exact, _, _ = field.exact()
    j_exact = _jacobians(exact, [field.sigma, field.rgb])
    return exact.detach().cpu().numpy(), j_exact


def _estimator_rows(field, scene, est_name, spec, n_values, seeds, base_seed, ref) -> list[dict]:
    """Rows of one estimator on one field: every N, mode eval and (stochastic) train seeds."""
    rays, near, far = field.canonical_rays(1)
    params = [field.sigma, field.rgb]
    exact, j_exact = ref
    rows = []
    for n in n_values:
        integrator = build_integrator(spec, int(n))
        runs = [("eval", -1)]
        if spec.get("stochastic", False):
            runs += [("train", s) for s in range(int(seeds))]
        for mode, seed in runs:
            gen = torch.Generator().manual_seed(int(base_seed) + max(seed, 0))
            t0 = time.perf_counter()
            out = integrator.render(field, rays, near, far, train=mode == "train", generator=gen)
            rgb = out.rgb[0]
            jac = _jacobians(rgb, params)
            if spec.get("gap_correction", False):  # the analytic reference row
                jac[0] = jac[0] + gap_correction(field.t_knots, field.sigma, field.rgb)
            ms = 1e3 * (time.perf_counter() - t0)
            est = rgb.detach().cpu().numpy()
            rows.append(
                {
                    "scene": str(scene),
                    "estimator": str(est_name),
                    "n": int(n),
                    "mode": mode,
                    "seed": int(seed),
                    "exact_r": exact[0],
                    "exact_g": exact[1],
                    "exact_b": exact[2],
                    "estimate_r": est[0],
                    "estimate_g": est[1],
                    "estimate_b": est[2],
                    "abs_error": float(np.abs(est - exact).mean()),
                    "grad_error": _rel(jac[0], j_exact[0]),
                    "grad_error_rgb": _rel(jac[1], j_exact[1]),
                    "density_evals": out.density_evals_per_ray,
                    "color_evals": out.color_evals_per_ray,
                    "ms": ms,
                }
            )
    return rows


def run_study(cfg) -> pd.DataFrame:
    """The study's tidy table: one row per scene × estimator × N × (mode, seed)."""
    from nvsbench.methods.fields.volume1d import Volume1DField

    rows = []
    for scene in cfg.scenes:
        field = Volume1DField(profile=str(scene))
        ref = _reference(field)
        for est_name, spec in cfg.estimators.items():
            rows += _estimator_rows(
                field, scene, est_name, spec, cfg.n_values, cfg.seeds, cfg.base_seed, ref
            )
    return pd.DataFrame(rows)


def run_floor_study(cfg) -> pd.DataFrame:
    """The SIGMA_FLOOR table's rows (``cfg.floor_study``): the estimator ``floor_study.estimator``
    with ``sigma_floor`` set to each of ``floors`` (column ``floor``), and the ``compare``
    estimators once (``floor`` NaN: their positions carry no IFT gradient), on one profile."""
    from nvsbench.methods.fields.volume1d import Volume1DField

    fs = cfg.floor_study
    field = Volume1DField(profile=str(fs.scene))
    ref = _reference(field)
    frames = []
    for floor in fs.floors:
        spec = OmegaConf.create(OmegaConf.to_container(cfg.estimators[fs.estimator]))
        spec = OmegaConf.merge(spec, {"kwargs": {"sigma_floor": float(floor)}})
        rows = _estimator_rows(
            field, fs.scene, fs.estimator, spec, fs.n_values, fs.seeds, cfg.base_seed, ref
        )
        frames.append(pd.DataFrame(rows).assign(floor=float(floor)))
    for name in fs.get("compare", []):
        rows = _estimator_rows(
            field, fs.scene, name, cfg.estimators[name], fs.n_values, fs.seeds, cfg.base_seed, ref
        )
        frames.append(pd.DataFrame(rows).assign(floor=np.nan))
    return pd.concat(frames, ignore_index=True)


def headline(df: pd.DataFrame, metric: str = "abs_error") -> pd.DataFrame:
    """Per scene × estimator × N: mean and std over train seeds for stochastic estimators, the
    eval value for deterministic ones (``std`` NaN)."""
    train = df[df["mode"] == "train"]
    stoch = train.groupby(["scene", "estimator", "n"])[metric].agg(["mean", "std"]).reset_index()
    det_names = set(df["estimator"]) - set(train["estimator"])
    det = df[(df["mode"] == "eval") & df["estimator"].isin(det_names)]
    det = det[["scene", "estimator", "n", metric]].rename(columns={metric: "mean"})
    det["std"] = np.nan
    return pd.concat([stoch, det], ignore_index=True)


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


def write_report(
    df: pd.DataFrame,
    cfg,
    out: str | Path,
    *,
    seconds: float | None = None,
    floor_df: pd.DataFrame | None = None,
) -> Path:
    """Write ``oned.csv``, ``oned.md`` and the figures into ``out`` (and ``oned_floor.csv`` with
    the SIGMA_FLOOR table when ``floor_df`` is given); return the md path."""
    from nvsbench.scenes.volumes1d import load_profile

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
    lines = ["# 1D integrator study: fog, wall, glass", ""]
    lines += [
        "Command: `nvs-oned "
        + f"out={out.as_posix()}`"
        + (f" ({seconds:.1f} s on a shared 2-core CPU)." if seconds is not None else "."),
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
    lines += [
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
    lines += MISSING_TERM
    lines += [
        "Density-gradient error ‖J_est − J_exact‖_F / ‖J_exact‖_F (mean over seeds in train",
        "mode; ours_trapezoid: its one deterministic value):",
        "",
        _grad_summary(h_grad, cfg.scenes, ns, order),
        "",
    ]
    if floor_df is not None:
        fs = cfg.floor_study
        p = load_profile(str(fs.scene))
        lines += [
            "## SIGMA_FLOOR",
            "",
            f"Profile `{fs.scene}`: t = {list(p.t)},",
            f"σ = {list(p.sigma)} (the wall behind a haze of σ = 1e-4 instead of empty",
            "space). The estimator is unbiased here for every",
            "floor at or below the haze density, and biased for larger floors. Density-gradient",
            f"error, mean ± std over {int(fs.seeds)} seeds (train mode), `oned_floor.csv`:",
            "",
            floor_table(floor_df),
            "",
        ]
        lines += FLOOR_VERDICT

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
    quad = h_err[h_err["estimator"] == "quadrature"].set_index(["scene", "n"])["mean"]
    ours = [e for e in order if e in ("ours_trapezoid", "ours_unbiased")]
    if len(quad) and ours:
        lines += [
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
                    r = h_err[
                        (h_err["scene"] == scene) & (h_err["estimator"] == e) & (h_err["n"] == n)
                    ]
                    cells.append(
                        f"{quad[(scene, n)] / max(float(r['mean'].iloc[0]), 1e-300):.1f}×"
                        if len(r)
                        else ""
                    )
                lines.append(f"| {scene} | {n} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "## Notes",
        "",
        "- The opacity-inversion gradient is the pointwise (reparameterization) derivative of the",
        "  estimator. Where the quantile function O^{-1}(y) jumps — across empty space between",
        "  two surfaces (glass → wall), or where density starts from zero (the knots that bound",
        "  the empty stretch before the wall) — moving the jump changes the colour by a boundary",
        "  term that no pointwise derivative sees, so those knots' gradients differ from the",
        "  exact ones whatever N. Quadrature-type estimators see that density directly.",
        "- Positions carry ∂t/∂Φ = −(∂Λ/∂Φ − ∂τ/∂Φ)/σ; below σ = SIGMA_FLOOR = 1e-3 the 1/σ",
        "  is replaced by σ/SIGMA_FLOOR² (`methods.integrators.inversion`), so a sample where",
        "  density vanishes does not move. ours_mis's positions carry no gradient at all.",
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{f}]({f})" for f in figures]
    lines.append("")
    md = out / "oned.md"
    md.write_text("\n".join(lines))
    return md


def run_and_write(cfg) -> pd.DataFrame:
    t0 = time.perf_counter()
    df = run_study(cfg)
    floor_df = run_floor_study(cfg) if cfg.get("floor_study") is not None else None
    seconds = time.perf_counter() - t0
    md = write_report(df, cfg, cfg.out, seconds=seconds, floor_df=floor_df)
    print(f"nvs-oned: {len(df)} rows in {seconds:.1f} s -> {md}")
    return df


def run_from_bench(cfg: DictConfig) -> pd.DataFrame:
    """Entry for ``nvs-bench experiment=oned``: this study's config with ``out=cfg.oned_out``."""
    study = OmegaConf.load(CONFIG_DIR / "oned.yaml")
    study.pop("defaults", None)
    study.pop("hydra", None)
    study.out = cfg.get("oned_out", study.out)
    return run_and_write(study)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="oned")
def hydra_main(cfg: DictConfig) -> None:
    run_and_write(cfg)


def main() -> None:
    """``nvs-oned``: a misused command line or config is refused in one line (exit 2) before
    the study runs (``nvsbench.bench.entry``)."""
    from nvsbench.bench.config_schema import check_oned
    from nvsbench.bench.entry import hydra_preflight

    hydra_preflight("nvs-oned", "oned", check_oned)
    hydra_main()


__all__ = [
    "run_study",
    "write_report",
    "headline",
    "integrator_kwargs",
    "build_integrator",
    "run_from_bench",
    "main",
]
