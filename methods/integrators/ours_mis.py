"""``ours_mis``: the colour of ``ours_unbiased`` with a density gradient that converges.

Why the plain opacity-inversion gradient is biased
--------------------------------------------------
RVS writes C = ∫_0^{y_max} c(O^{-1}(y)) dy and differentiates the integrand pointwise, through
the implicit-function gradient of t = O^{-1}(y). Where σ ≡ 0 on a gap (a, b) the quantile
function jumps from a to b at the level y_a = O(a), and moving that jump changes C by a term
that no pointwise derivative contains. For a density knot k with hat function φ_k the missing
part of ∂C/∂σ_k is (``bench.oned.study.gap_correction`` evaluates it on the 1D profiles)

    ΔJ_k = Σ_gaps [ T(a) ∫_a^b (c(t) - c(b)) φ_k(t) dt + (c(a) - c(b)) T(a) ∂Λ(a)/∂σ_k ],

whatever the number of samples (a trailing gap ends at the last knot, whose colour is c(b)):
the first term is density added inside the gap, which absorbs light of the gap's colour (no
sample ever lands there), the second the jump level y_a moving with the density in front of
the gap, so it reaches knots far in front of a gap. ΔJ needs the gaps, which a 3D field does
not declare; hence the estimator below. Where σ > 0 but tiny the pointwise derivative is
unbiased but needs N·O(gap) ≫ 1 samples, and SIGMA_FLOOR's damping of 1/σ makes it biased.
This docstring is the one derivation of ΔJ; the 1D report and ``gap_correction`` cite it.

The estimator
-------------
Differentiate the t-integral instead: with p(t) = σ(t) T(t) on [near, far] (length L),

    ∇C = ∫ p ∇c dt  +  ∫ c ∇p dt,        ∇p = T (∇σ - σ ∇Λ(t)),     ∫ ∇p dt = ∇y_max,

where ∇c and ∇σ are at fixed t (the colour and density paths of the field's parameters Φ).
The first term is what ``ours_unbiased`` already estimates well: Σ_i Δy c(t_i) at the n_q
opacity-quantile samples t_i, here with the positions detached. The second needs samples where
∇p ≠ 0 but p = 0 (the gaps), so it takes the n_q quantile samples (density p/y_max) together with
M samples stratified uniformly in t (density 1/L), all detached, weighted by the balance
heuristic of multiple importance sampling: with N = n_q + M,

    N q(t) = n_q p(t) / y_max + M / L,
    ∫ c ∇p dt ≈ Σ_{all N samples s} (c_s - b) ∇p_s / (N q(t_s))  +  b ∇y_max,

unbiased for any control variate b that does not depend on the samples (stratification within
each technique keeps each technique's marginal density, so the multi-sample MIS estimator stays
unbiased). b = sg(C / y_max), the ray's mean colour, removes the part of c that does not vary
along the ray, whose integral against ∇p is exactly b ∇y_max. The weights 1/(N q) ≤ L / M are
bounded, so the estimator has finite variance and its error falls as N^{-1/2}.

The forward value is the opacity-quantile estimate alone (the uniform samples would only add
variance to it): the returned colour is

    sg(C_val) + (S_c - sg(S_c)) + (S_d - sg(S_d)),
    C_val = Σ_i Δy c(t_i),  S_c = Σ_i sg(Δy) c(t_i),
    S_d = Σ_s sg(c_s - b) p_s / sg(N q_s) + b y_max,

whose value is C_val, i.e. ``ours_unbiased`` with n_samples = n_q and the same random numbers,
and whose gradient is the unbiased estimate above. The expected depth gets the same treatment
with "colour" t. No position carries the implicit-function gradient, so SIGMA_FLOOR plays no
part here. When no gradient is requested (evaluation under ``torch.no_grad``) the uniform
samples would serve nothing and all n_samples colour evaluations go to opacity quantiles: the
render is then exactly ``ours_unbiased`` with the same budget.

Opacity sources: with the field's exact optical depth, σ at a sample comes from the colour
evaluation itself (one ``forward``) and Λ(t) from one ``optical_depth`` call at the N samples;
with a density spline (fields without one) σ and Λ are the spline's, so the gradient is that of
the colour of the spline's opacity, which is what the value estimates, and flows to the field
through the knot densities. Rays with y_max = 0 keep the uniform samples only (weights L / M):
their density gradient is what grows density from an empty start.
"""

from __future__ import annotations

import torch
from torch import Tensor

from nvsbench.methods.integrators.base import RenderOut
from nvsbench.methods.integrators.estimators import stratified_fractions, stratified_in_y
from nvsbench.methods.integrators.inversion import levels_to_tau
from nvsbench.methods.integrators.opacity_inversion import (
    EMPTY_RAY_OPACITY,
    OpacityInversion,
    OursUnbiased,
)
from nvsbench.methods.integrators.query import query_field
from nvsbench.methods.integrators.sampling import stratified_levels
from nvsbench.methods.rays import Rays

# Share M / N of the colour evaluations spent on samples uniform in t (the defensive part of the
# mixture): more M lowers the density-gradient error, fewer leaves more quantiles for the colour
# value. Why 1/4: docs/design.md §11 ("ours_mis's uniform fraction").
UNIFORM_FRACTION = 0.25


def mis_weights(p_over_ymax: Tensor, length: Tensor, n_quantile: int, n_uniform: int) -> Tensor:
    """Balance-heuristic weights 1 / (N q(t)) ``[n_rays, m]`` of the quantile/uniform mixture.

    Args:
        p_over_ymax: ``[n_rays, m]`` p(t)/y_max at the samples (the quantile technique's
            density; 0 on rays with no opacity, where that technique draws nothing).
        length: ``[n_rays]`` L = far - near (the uniform technique's density is 1/L).
        n_quantile, n_uniform: samples of each technique (N = their sum).

    Returns L / (n_q L p/y_max + M): at most L / M, 0 on rays of length 0.

    Example:
        >>> mis_weights(torch.tensor([[0.0, 1.0]]), torch.tensor([2.0]), 3, 1)  # 2/(0+1), 2/(6+1)
        tensor([[2.0000, 0.2857]])
    """
    if p_over_ymax.ndim != 2 or length.shape != p_over_ymax.shape[:1]:
        raise ValueError(
            f"p_over_ymax must be [n_rays, m] and length [n_rays]; got "
            f"{tuple(p_over_ymax.shape)}, {tuple(length.shape)}"
        )
    if n_uniform < 1:
        raise ValueError(f"mis_weights needs n_uniform >= 1 (bounded weights), got {n_uniform}")
    L = length[:, None]
    return L / (n_quantile * L * p_over_ymax + n_uniform)


def mis_density_path(
    values: Tensor, p: Tensor, weights: Tensor, y_max: Tensor, baseline: Tensor
) -> Tensor:
    """S_d = Σ_s w_s (v_s - b) p_s + b y_max ``[n_rays, c]``: its gradient is the MIS estimate
    of ∫ v ∇p dt (``values``, ``weights`` and ``baseline`` are used detached).

    Args:
        values: ``[n_rays, m, c]`` integrand v at the samples (colour, or t for depth).
        p: ``[n_rays, m]`` σ T at the samples, with graph to the density parameters.
        weights: ``[n_rays, m]`` 1/(N q) (:func:`mis_weights`; 0 for samples to ignore).
        y_max: ``[n_rays]`` the ray's opacity, with graph.
        baseline: ``[n_rays, c]`` control variate b.
    """
    if values.ndim != 3 or p.shape != values.shape[:2] or weights.shape != p.shape:
        raise ValueError(
            f"values [n_rays, m, c], p and weights [n_rays, m] expected; got "
            f"{tuple(values.shape)}, {tuple(p.shape)}, {tuple(weights.shape)}"
        )
    v, w, b = values.detach(), weights.detach(), baseline.detach()
    return (w[..., None] * (v - b[:, None]) * p[..., None]).sum(1) + b * y_max[:, None]


def with_gradient_of(value: Tensor, *surrogates: Tensor) -> Tensor:
    """``value`` (detached) carrying the sum of the surrogates' gradients."""
    out = value.detach()
    for s in surrogates:
        out = out + (s - s.detach())
    return out


class OursMIS(OpacityInversion):
    """Opacity-quantile colour, multiple-importance-sampled density gradient (module docstring).

    Args:
        n_samples: colour evaluations per ray N (≥ 2); in training n_uniform = clamp(round(
            uniform_fraction·N), 1, N - 1) of them are uniform in t, the rest opacity quantiles.
        uniform_fraction: M / N.
        **source: the opacity source's keywords (n_density, use_exact, bisection_tol,
            knot_jitter, n_refine, sigma_floor), as for
            :class:`~methods.integrators.opacity_inversion.OursUnbiased`.

    Example:
        >>> from nvsbench.methods.fields.volume1d import Volume1DField
        >>> field = Volume1DField(profile="wall"); rays, near, far = field.canonical_rays(1)
        >>> out = OursMIS(n_samples=8).render(field, rays, near, far, train=True,
        ...                                   generator=torch.Generator().manual_seed(0))
        >>> out.color_evals, out.extras["n_quantile"], out.extras["n_uniform"]
        (8, 6, 2)
    """

    name = "ours_mis"

    def __init__(
        self, n_samples: int = 16, *, uniform_fraction: float = UNIFORM_FRACTION, **source
    ):
        if n_samples < 2:
            raise ValueError(f"ours_mis: n_samples must be >= 2, got {n_samples}")
        if not 0.0 < uniform_fraction < 1.0:
            raise ValueError(
                f"ours_mis: uniform_fraction must be in (0, 1), got {uniform_fraction}"
            )
        super().__init__(n_samples, **source)
        self.uniform_fraction = float(uniform_fraction)
        self.n_uniform = min(n_samples - 1, max(1, round(uniform_fraction * n_samples)))
        self.n_quantile = n_samples - self.n_uniform
        # What a render without gradients is (same opacity source, all N samples quantiles).
        self.plain = OursUnbiased(n_samples, **source)

    def render(
        self,
        field,
        rays: Rays,
        near: Tensor,
        far: Tensor,
        *,
        train: bool,
        generator: torch.Generator | None = None,
    ) -> RenderOut:
        if not (torch.is_grad_enabled() and any(p.requires_grad for p in field.parameters())):
            out = self.plain.render(field, rays, near, far, train=train, generator=generator)
            out.extras.update({"n_quantile": self.n_samples, "n_uniform": 0})
            return out
        src = self._source(field, rays, near, far, train=train, generator=generator)
        n_q, n_u = self.n_quantile, self.n_uniform
        n_rays, kw = len(rays), {"dtype": near.dtype, "device": near.device}
        # Same draws, in the same order, as OursUnbiased(n_samples=n_q): the quantiles first.
        edges, levels = stratified_fractions(n_rays, n_q, jitter=train, generator=generator, **kw)
        t_q = src.invert(levels_to_tau(levels, src.lam_far).detach())
        u = stratified_levels((n_rays, n_u), jitter=train, generator=generator, **kw)
        t_u = src.near[:, None] + (src.far - src.near)[:, None] * u  # the field's tight bounds
        t = torch.cat([t_q, t_u], -1)
        # Every ray needs its uniform samples (an empty ray's gradient grows density), so all
        # rays are evaluated; quantile samples on rays without opacity get weight 0.
        s = query_field(field, rays, t)
        y_max = src.y_max
        y_edges = edges * y_max[:, None]
        colour = stratified_in_y(y_edges, s.rgb[:, :n_q])
        depth = stratified_in_y(y_edges, t_q[..., None])[:, 0]
        colour, depth = self._mis_gradient(src, s, t, y_edges, colour, depth)
        out = self._out(src, colour, depth, s.color_evals, rays, t, levels * y_max[:, None])
        out.extras.update({"n_quantile": n_q, "n_uniform": n_u})
        return out

    def _mis_gradient(self, src, s, t, y_edges, colour, depth):
        """(colour, depth) with the values given and the gradients of the module docstring."""
        n_q, n_u = self.n_quantile, self.n_uniform
        y_max = src.y_max
        active = y_max > EMPTY_RAY_OPACITY
        lam = src.lam(t)
        sigma = src.sigma_with_graph(t, s.sigma)
        p = sigma * torch.exp(-lam)  # [n_rays, N], graph to the density parameters
        y_hat = y_max.detach()
        with torch.no_grad():
            safe_y = torch.where(active, y_hat, torch.ones_like(y_hat))
            ratio = torch.where(active[:, None], p.detach() / safe_y[:, None], 0.0)
            w = mis_weights(ratio, src.far - src.near, n_q, n_u)
            # The quantile technique draws nothing on rays without opacity.
            w[:, :n_q] = torch.where(active[:, None], w[:, :n_q], 0.0)
            value = torch.cat([colour, depth[:, None]], -1).detach()
            baseline = torch.where(active[:, None], value / safe_y[:, None], 0.0)
        v = torch.cat([s.rgb.detach(), t[..., None]], -1)
        s_d = mis_density_path(v, p, w, y_max, baseline)
        dy = (y_edges[:, 1:] - y_edges[:, :-1]).detach()
        s_c = (dy[..., None] * s.rgb[:, :n_q]).sum(1)  # the colour path, ∫ p ∇c dt
        return with_gradient_of(colour, s_c, s_d[:, :3]), with_gradient_of(depth, s_d[:, 3])


__all__ = ["UNIFORM_FRACTION", "mis_weights", "mis_density_path", "with_gradient_of", "OursMIS"]
