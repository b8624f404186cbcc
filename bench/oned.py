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
from nvsbench.methods.integrators.inversion import SIGMA_FLOOR

CONFIG_PATH = str(CONFIG_DIR)
P_OF_T_POINTS = 4000  # grid of the p(t) curves in the figure (plot resolution only)
PLOT_FLOOR = 1e-17  # errors are clipped to this on log axes (float64 rounding level)


# "Falls with N": the mean error at the largest N is at least this factor below the smallest N's.
# Far above the seed-to-seed noise of a mean over the study's seeds, so noise alone does not
# pass; a factor this large over the table's budgets is what convergence looks like there.
FALLS_FACTOR = 2.0


def _mean_at(h: pd.DataFrame, scene: str, est: str, n: int) -> float | None:
    """The headline mean of ``est`` on ``scene`` at budget ``n`` (None where it did not run)."""
    r = h[(h["scene"] == scene) & (h["estimator"] == est) & (h["n"] == n)]
    v = float(r["mean"].iloc[0]) if len(r) else np.nan
    return v if np.isfinite(v) else None


def trend(first: float, last: float) -> str:
    """``"falls"`` / ``"grows"`` when ``last`` is :data:`FALLS_FACTOR` below / above ``first``,
    else ``"flat"``."""
    if last * FALLS_FACTOR <= first:
        return "falls"
    if last >= first * FALLS_FACTOR:
        return "grows"
    return "flat"


def gradient_findings(h: pd.DataFrame, scenes, ns, order) -> list[str]:
    """Per scene, from the headline means ``h``: which estimator has the lowest error at the
    largest N (and how far below the next it is), and whose error falls with N and whose not."""
    lines = []
    lo, hi = int(ns[0]), int(ns[-1])
    for scene in map(str, scenes):
        at_hi = {e: v for e in order if (v := _mean_at(h, scene, e, hi)) is not None}
        if not at_hi:
            continue
        ranked = sorted(at_hi, key=at_hi.get)
        best = ranked[0]
        text = f"- {scene}: lowest at N={hi}: {best} ({at_hi[best]:.3g})"
        if len(ranked) > 1:
            nxt = ranked[1]
            ratio = at_hi[nxt] / max(at_hi[best], 1e-300)
            text += f", {ratio:.3g}× below the next, {nxt} ({at_hi[nxt]:.3g})"
        if lo < hi:
            kinds: dict[str, list[str]] = {"falls": [], "flat": [], "grows": []}
            for e in order:
                first, last = _mean_at(h, scene, e, lo), _mean_at(h, scene, e, hi)
                if first is not None and last is not None:
                    kinds[trend(first, last)].append(e)
            text += f"; from N={lo} to N={hi} it falls by {FALLS_FACTOR:g}× or more for "
            rest = kinds["flat"] + kinds["grows"]
            if not rest:
                text += "every estimator"
            else:
                text += f"{', '.join(kinds['falls']) or 'none'}; not for {', '.join(rest)}"
        lines.append(text + ".")
    return lines


def gap_term_finding(h: pd.DataFrame, scenes, ns) -> list[str]:
    """Where ours_unbiased's density-gradient error does not fall with N but that of
    ours_unbiased_dj (the same plus the analytic ΔJ) does: there ΔJ is what was missing."""
    lo, hi = int(ns[0]), int(ns[-1])
    if lo >= hi or not {"ours_unbiased", "ours_unbiased_dj"} <= set(h["estimator"]):
        return []
    fixed = []
    for scene in map(str, scenes):
        trends = []
        for e in ("ours_unbiased", "ours_unbiased_dj"):
            first, last = _mean_at(h, scene, e, lo), _mean_at(h, scene, e, hi)
            trends.append(None if first is None or last is None else trend(first, last))
        if trends[0] != "falls" and trends[1] == "falls":
            fixed.append(scene)
    if not fixed:
        return [
            f"No profile here where ours_unbiased's error fails to fall from N={lo} to N={hi} "
            "and ours_unbiased_dj's falls.",
            "",
        ]
    return [
        f"On {', '.join(fixed)} ours_unbiased's error does not fall from N={lo} to N={hi} and "
        "ours_unbiased_dj's does: adding ΔJ is what makes the pointwise gradient converge there.",
        "",
    ]


def floor_findings(fdf: pd.DataFrame, train_max_n: int) -> list[str]:
    """What the SIGMA_FLOOR table shows, from its own rows (train mode): whether the floors
    agree at the summary tables' budgets (N ≤ ``train_max_n``: their means within twice the largest
    standard error), whose error falls from the smallest to the largest N (each floor, and each
    estimator without IFT), and the largest seed spread."""
    train = fdf[fdf["mode"] == "train"]
    g = train.groupby(["estimator", "floor", "n"], dropna=False)["grad_error"]
    s = g.agg(["mean", "std", "count"]).reset_index()
    ns = sorted(set(int(n) for n in s["n"]))
    floors = s[s["floor"].notna()]
    lines = []
    low = floors[floors["n"] <= train_max_n]
    if len(low):
        agree = all(
            k["mean"].max() - k["mean"].min() <= 2 * (k["std"] / np.sqrt(k["count"])).max()
            for _, k in low.groupby("n")
        )
        span = f"{low['mean'].min():.3g}–{low['mean'].max():.3g}"
        lines.append(
            f"At N ≤ {train_max_n} (the summary tables' budgets) every floor gives the same error "
            f"at each N ({span} over those N; within twice the standard error over seeds)."
            if agree
            else f"At N ≤ {train_max_n} the floors' errors differ ({span})."
        )
    falls, not_falls = [], []
    for (est, floor), k in s.groupby(["estimator", "floor"], dropna=False):
        k = k.set_index("n")["mean"]
        if ns[0] < ns[-1] and ns[0] in k.index and ns[-1] in k.index:
            label = f"{est} (no IFT)" if np.isnan(floor) else f"floor {floor:g}"
            first, last = float(k[ns[0]]), float(k[ns[-1]])
            words = f"{label} ({first:.3g} → {last:.3g})"
            (falls if trend(first, last) == "falls" else not_falls).append(words)
    if falls or not_falls:
        lines.append(
            f"From N={ns[0]} to N={ns[-1]} the error falls by {FALLS_FACTOR:g}× or more for "
            f"{', '.join(falls) or 'none'}; not for {', '.join(not_falls) or 'none'}."
        )
    if s["std"].notna().any():
        w = s.loc[s["std"].idxmax()]
        label = f"{w['estimator']} (no IFT)" if np.isnan(w["floor"]) else f"floor {w['floor']:g}"
        lines.append(
            f"The largest seed spread: std {w['std']:.2g} around a mean of {w['mean']:.3g} at "
            f"N={int(w['n'])}, {label}."
        )
    return lines + ["", "Why SIGMA_FLOOR stays what it is: docs/design.md §5 (Gradients).", ""]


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
    estimator misses of ∂C/∂σ_k as N → ∞ (derived in :mod:`methods.integrators.ours_mis`), for
    a profile whose gaps (maximal runs of segments with σ = 0 at both knots) are known exactly.

    σ is linear in its knots (hat functions φ_k), so on a gap segment of length h with colours
    c_j, c_{j+1} the gap integral is closed form: ∫_0^1 (c(u) - c_b)(1 - u) h du =
    h [(c_j - c_b)/3 + (c_{j+1} - c_b)/6] for the hat of knot j, the mirror image for knot j + 1.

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
