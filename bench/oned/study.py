"""The 1D integrator study on fog / wall / glass (docs/design.md §1, §5, §8); ``nvs-oned`` runs it
(:mod:`nvsbench.bench.oned.cli`).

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
:func:`run_study` returns the tidy DataFrame; :func:`nvsbench.bench.oned.report.write_report`
writes the CSV, the markdown report and the figures.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from nvsbench.configs import CONFIG_DIR

CONFIG_PATH = str(CONFIG_DIR)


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


__all__ = [
    "run_study",
    "headline",
    "integrator_kwargs",
    "build_integrator",
]
