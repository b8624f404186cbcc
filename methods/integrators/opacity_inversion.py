"""Opacity-inversion integrators: reparameterized volume sampling (RVS).

Morozov, Rakitin, Desheulin, Vetrov, Struminsky, "Differentiable Rendering with Reparameterized
Volume Sampling" (AISTATS 2024, arXiv 2302.10970). The rendering integral is rewritten in opacity
space, C = ∫_0^{y_max} c(O^{-1}(y)) dy with y_max = O(t_far), so colour is needed only at a few
opacity quantiles t = O^{-1}(y). Sample positions are differentiable: they carry the
implicit-function gradient (:func:`methods.integrators.inversion.attach_ift_gradient`), and
y_max carries ∂O/∂Φ directly.

Where O comes from (:class:`OpacitySource`):
  * the field's exact ``optical_depth(rays, t)`` when it has one (inverted by the field's
    ``invert_optical_depth`` when callable, else by bisection; a field may instead offer
    ``optical_depth_along(rays)``, an object with ``__call__(t)`` and ``invert(tau, near,
    far)`` whose per-ray structure is built once per render); the IFT needs σ(t) at the
    samples, which costs one density evaluation per sample, and only when gradients are on;
  * otherwise a piecewise-linear density spline through ``n_density`` density-only samples at
    knots on [near, far] (exact Λ of the spline, closed-form inversion). The end knots sit at
    near and far; in training the interior knots are stratified (knot k uniform in
    [near + (k - ½)h, near + (k + ½)h], h = (far - near)/(K - 1)), so that, as with NeRF's
    stratified quadrature, the field is supervised everywhere along the ray and not only at K
    fixed depths; at test time they are equally spaced.

Rays with y_max exactly 0 (nothing along them, e.g. all points outside ``occupied``) get colour 0
without any colour evaluation; their depth is 0.
"""

from __future__ import annotations

import torch
from torch import Tensor

from nvsbench.methods.integrators.base import Integrator, RenderOut
from nvsbench.methods.integrators.compositing import accumulate, render_weights
from nvsbench.methods.integrators.estimators import (
    stratified_fractions,
    stratified_in_y,
    trapezoid_fractions,
    trapezoid_in_y,
)
from nvsbench.methods.integrators.inversion import (
    BISECTION_TOL,
    SIGMA_FLOOR,
    attach_ift_gradient,
    invert_bisection,
    invert_spline,
    levels_to_tau,
    spline_density,
    spline_optical_depth,
)
from nvsbench.methods.integrators.query import field_ray_bounds, query_field
from nvsbench.methods.rays import Rays

# Rays with y_max at or below this have no colour evaluated. Exactly 0: dropping rays with any
# positive opacity would silently drop the gradient c·∂y_max/∂Φ that grows density from an
# almost-empty start.
EMPTY_RAY_OPACITY = 0.0


def spline_knots(
    near: Tensor,
    far: Tensor,
    k: int,
    *,
    jitter: bool = False,
    generator: torch.Generator | None = None,
) -> Tensor:
    """``k`` increasing knots ``[n_rays, k]`` from ``near`` to ``far`` (both ``[n_rays]``).

    Equally spaced; with ``jitter`` each interior knot is uniform in its own cell of width
    (far - near)/(k - 1) centred on its equally spaced position (cells do not overlap, so the
    knots stay sorted). The end knots are always near and far.

    Example:
        >>> spline_knots(torch.tensor([0.0]), torch.tensor([4.0]), 5)
        tensor([[0., 1., 2., 3., 4.]])
    """
    u = torch.linspace(0.0, 1.0, k, dtype=near.dtype, device=near.device).expand(len(near), k)
    if jitter and k > 2:
        shift = torch.rand(len(near), k - 2, generator=generator, dtype=near.dtype)
        shift = (shift.to(near.device) - 0.5) / (k - 1)
        u = torch.cat([u[:, :1], u[:, 1:-1] + shift, u[:, -1:]], -1)
    return near[:, None] + (far - near)[:, None] * u


def refine_knots(
    knots_t: Tensor,
    knots_sigma: Tensor,
    near: Tensor,
    far: Tensor,
    m: int,
    *,
    jitter: bool = False,
    generator: torch.Generator | None = None,
) -> Tensor:
    """``m`` more knot positions ``[n_rays, m]`` where a first density spline has its opacity.

    One position per stratum of equal opacity of the spline through (``knots_t``,
    ``knots_sigma``): t = O_1^{-1}(Y), Y uniform in the stratum when ``jitter``, else its
    centre. A spline through the union of both knot sets resolves a surface that the first one
    smears over a whole knot interval. Rays whose first spline has no opacity get the same
    strata in t instead (uniform on [near, far]), so that density the first knots missed can
    still be found.

    The positions are detached, as NeRF's fine samples are: they say where σ is sampled, and
    the spline stays differentiable in σ at every knot. (Attaching the implicit-function
    gradient to them as well, so that the gradient flows through the field's spatial
    derivative at these knots, made nerf on lego_truck train to 18.9 dB instead of 29.4 dB
    at the standard budget, and 1.6× slower.)
    """
    with torch.no_grad():
        sigma = knots_sigma.detach()
        _, levels = stratified_fractions(
            len(near), m, jitter=jitter, generator=generator, dtype=near.dtype, device=near.device
        )
        lam_far = spline_optical_depth(knots_t, sigma, far[:, None])[:, 0]
        t = invert_spline(knots_t, sigma, levels_to_tau(levels, lam_far))
        t_uniform = near[:, None] + (far - near)[:, None] * levels
        return torch.where((lam_far > 0)[:, None], t, t_uniform)


def _needs_grad(field, *tensors: Tensor) -> bool:
    if not torch.is_grad_enabled():
        return False
    return any(p.requires_grad for p in field.parameters()) or any(t.requires_grad for t in tensors)


class OpacitySource:
    """O along each ray: Λ relative to ``near``, its total, inversion and the IFT gradient.

    Args:
        field: the field; ``use_exact=None`` uses its ``optical_depth`` when it has one.
        n_density: knots K of the density spline (when no exact optical depth is used).
        jitter: stratify the spline's interior knots (training); False: equally spaced.
        generator: random source of the jitter.
        n_refine: extra knots at opacity quantiles of the first spline (:func:`refine_knots`);
            the spline then runs through all n_density + n_refine knots.
        sigma_floor: density below which :meth:`place` damps the IFT's 1/σ
            (:func:`~methods.integrators.inversion.regularised_inverse_density`; 0: plain 1/σ).
    """

    def __init__(
        self,
        field,
        rays: Rays,
        near: Tensor,
        far: Tensor,
        *,
        n_density: int,
        use_exact: bool | None = None,
        bisection_tol: float = BISECTION_TOL,
        jitter: bool = False,
        generator: torch.Generator | None = None,
        n_refine: int = 0,
        sigma_floor: float = SIGMA_FLOOR,
    ):
        self.sigma_floor = float(sigma_floor)
        if near.shape != (len(rays),) or far.shape != near.shape:
            raise ValueError(
                f"near/far must be [n_rays={len(rays)}], got {tuple(near.shape)}, "
                f"{tuple(far.shape)}"
            )
        self.field, self.rays, self.near, self.far = field, rays, near, far
        self.exact = hasattr(field, "optical_depth") if use_exact is None else use_exact
        self.bisection_tol = bisection_tol
        self.density_evals = 0
        self.optical_depth_calls = 0
        self._along = None
        if self.exact:
            # A field that builds per-ray structure for its exact Λ (grid crossings) may offer
            # optical_depth_along(rays): built once, it serves the ends, the inversion and the
            # samples. Otherwise one call serves both ends.
            along = getattr(field, "optical_depth_along", None)
            if callable(along):
                self._along = along(rays)
            ends = self._depth(torch.stack([near, far], dim=-1))
            self.lam_near = ends[:, 0]
            self.lam_far = ends[:, 1] - self.lam_near
            self.optical_depth_calls += 1
        else:
            if n_density < 2:
                raise ValueError(f"the density spline needs n_density >= 2 knots, got {n_density}")
            knots_t = spline_knots(near, far, n_density, jitter=jitter, generator=generator)
            s = query_field(field, rays, knots_t, color=False)
            knots_sigma = s.sigma
            self.density_evals += s.density_evals
            if n_refine > 0:
                t_ref = refine_knots(
                    knots_t, knots_sigma, near, far, n_refine, jitter=jitter, generator=generator
                )
                s = query_field(field, rays, t_ref, color=False)
                self.density_evals += s.density_evals
                knots_t, order = torch.sort(torch.cat([knots_t, t_ref], -1), -1)
                knots_sigma = torch.cat([knots_sigma, s.sigma], -1).gather(-1, order)
            self.knots_t, self.knots_sigma = knots_t, knots_sigma
            self.lam_far = spline_optical_depth(self.knots_t, self.knots_sigma, far[:, None])[:, 0]

    @property
    def y_max(self) -> Tensor:
        """Opacity of the whole ray ``[n_rays]`` (differentiable)."""
        return -torch.expm1(-self.lam_far)

    def _depth(self, t: Tensor) -> Tensor:
        if self._along is not None:
            return self._along(t)
        return self.field.optical_depth(self.rays, t)

    def lam(self, t: Tensor) -> Tensor:
        """Λ(t) - Λ(near) ``[n_rays, m]``, differentiable in the field's parameters."""
        if self.exact:
            self.optical_depth_calls += 1
            return self._depth(t) - self.lam_near[:, None]
        return spline_optical_depth(self.knots_t, self.knots_sigma, t)

    def invert(self, tau: Tensor) -> Tensor:
        """t ``[n_rays, m]`` with Λ(t) - Λ(near) = τ (no gradient)."""
        if not self.exact:
            return invert_spline(self.knots_t, self.knots_sigma, tau)
        if self._along is not None and hasattr(self._along, "invert"):
            with torch.no_grad():
                return self._along.invert(tau.detach(), self.near, self.far).detach()
        inverse = getattr(self.field, "invert_optical_depth", None)
        if callable(inverse):
            with torch.no_grad():
                return inverse(self.rays, tau.detach(), self.near, self.far).detach()
        lam_near = self.lam_near.detach()

        def depth(t):
            return self.field.optical_depth(self.rays, t) - lam_near[:, None]

        with torch.no_grad():
            t, calls = invert_bisection(depth, tau, self.near, self.far, tol=self.bisection_tol)
        self.optical_depth_calls += calls
        return t

    def sigma(self, t: Tensor) -> Tensor:
        """σ(t) ``[n_rays, m]`` of this source, detached (for the IFT denominator)."""
        with torch.no_grad():
            if not self.exact:
                return spline_density(self.knots_t, self.knots_sigma, t)
            s = query_field(self.field, self.rays, t, color=False)
            self.density_evals += s.density_evals
            return s.sigma

    def place(self, frac: Tensor) -> Tensor:
        """Differentiable samples t = O^{-1}(frac·y_max) ``[n_rays, m]``."""
        tau = levels_to_tau(frac, self.lam_far)
        t0 = self.invert(tau.detach())
        if not _needs_grad(self.field, tau):
            return t0
        return attach_ift_gradient(
            t0, self.lam(t0.detach()), tau, self.sigma(t0), floor=self.sigma_floor
        )


def _colour_at(field, rays: Rays, t: Tensor, active: Tensor):
    """Evaluate ``field`` at ``t`` ``[n_rays, m]`` on ``active`` rays only → (sigma, rgb, evals)."""
    if bool(active.all()):
        s = query_field(field, rays, t)
        return s.sigma, s.rgb, s.density_evals
    idx = active.nonzero(as_tuple=True)[0]
    sigma = t.new_zeros(t.shape)
    rgb = t.new_zeros(*t.shape, 3)
    if idx.numel() == 0:
        return sigma, rgb, 0
    s = query_field(field, rays.index(idx), t[idx])
    return sigma.index_put((idx,), s.sigma), rgb.index_put((idx,), s.rgb), s.density_evals


class OpacityInversion(Integrator):
    """Base of the RVS integrators: ``n_samples`` colour evaluations per ray.

    Args:
        n_samples: colour evaluations per ray (n).
        n_density: knots K of the density spline when the field has no exact optical depth.
        use_exact: None = exact optical depth when the field has it; False forces the spline.
        bisection_tol: bracket width of the bisection inverse (units of t).
        knot_jitter: stratify the spline's interior knots in training (see
            :func:`spline_knots`); False keeps them equally spaced always.
        n_refine: knots added at opacity quantiles of the n_density-knot spline
            (:func:`refine_knots`); 0: the spline has n_density equally spread knots.
        sigma_floor: IFT damping of the sample positions (:class:`OpacitySource`); the 1D
            study's SIGMA_FLOOR table varies it (reports/oned.md).
    """

    name = "opacity_inversion"

    def __init__(
        self,
        n_samples: int = 16,
        n_density: int = 64,
        use_exact: bool | None = None,
        bisection_tol: float = BISECTION_TOL,
        knot_jitter: bool = True,
        n_refine: int = 0,
        *,
        sigma_floor: float = SIGMA_FLOOR,
    ):
        if n_samples < 1:
            raise ValueError(f"{self.name}: n_samples must be >= 1, got {n_samples}")
        if not sigma_floor >= 0:
            raise ValueError(f"{self.name}: sigma_floor must be >= 0, got {sigma_floor}")
        self.sigma_floor = float(sigma_floor)
        if n_refine < 0:
            raise ValueError(f"{self.name}: n_refine must be >= 0, got {n_refine}")
        self.n_samples, self.n_density, self.n_refine = n_samples, n_density, n_refine
        self.use_exact, self.bisection_tol = use_exact, bisection_tol
        self.knot_jitter = knot_jitter

    def _source(
        self,
        field,
        rays,
        near,
        far,
        *,
        train: bool = False,
        generator: torch.Generator | None = None,
    ) -> OpacitySource:
        near, far = field_ray_bounds(field, rays, near, far)
        return OpacitySource(
            field,
            rays,
            near,
            far,
            n_density=self.n_density,
            use_exact=self.use_exact,
            bisection_tol=self.bisection_tol,
            jitter=train and self.knot_jitter,
            generator=generator,
            n_refine=self.n_refine,
            sigma_floor=self.sigma_floor,
        )

    def _out(self, src: OpacitySource, rgb, depth, color_evals, rays, t, y) -> RenderOut:
        return RenderOut(
            rgb=rgb,
            opacity=src.y_max,
            depth=depth,
            density_evals=src.density_evals + color_evals,
            color_evals=color_evals,
            n_rays=len(rays),
            extras={
                "t": t,
                "y": y,
                "optical_depth_calls": src.optical_depth_calls,
                "exact_opacity": src.exact,
            },
        )


class OursTrapezoid(OpacityInversion):
    """Trapezoid in opacity space: y_j = j·y_max/(n-1), C ≈ Σ Δy (c(t_j) + c(t_{j+1}))/2.

    Deterministic (``train`` changes nothing). Needs n ≥ 2.

    Example:
        >>> from methods.fields.volume1d import Volume1DField
        >>> field = Volume1DField(profile="fog"); rays, near, far = field.canonical_rays(1)
        >>> out = OursTrapezoid(n_samples=8).render(field, rays, near, far, train=False)
        >>> tuple(out.rgb.shape), out.color_evals, round(out.opacity.item(), 4)   # 1 - e^-1.6
        ((1, 3), 8, 0.7981)
    """

    name = "ours_trapezoid"

    def __init__(
        self,
        n_samples: int = 16,
        n_density: int = 64,
        use_exact: bool | None = None,
        bisection_tol: float = BISECTION_TOL,
        knot_jitter: bool = True,
        n_refine: int = 0,
    ):
        if n_samples < 2:
            raise ValueError(f"ours_trapezoid: n_samples must be >= 2, got {n_samples}")
        super().__init__(n_samples, n_density, use_exact, bisection_tol, knot_jitter, n_refine)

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
        src = self._source(field, rays, near, far, train=train, generator=generator)
        frac = trapezoid_fractions(len(rays), self.n_samples, dtype=near.dtype, device=near.device)
        t = src.place(frac)
        y = frac * src.y_max[:, None]
        active = src.y_max > EMPTY_RAY_OPACITY
        _, rgb, evals = _colour_at(field, rays, t, active)
        colour = trapezoid_in_y(y, rgb)
        depth = trapezoid_in_y(y, t[..., None])[:, 0]
        return self._out(src, colour, depth, evals, rays, t, y)


class OursUnbiased(OpacityInversion):
    """Stratified Monte Carlo in opacity space: Y_i ~ U[y_i, y_{i+1}], y_i = i·y_max/n,
    C ≈ Σ (y_{i+1} - y_i) c(O^{-1}(Y_i)). Unbiased for C of the source's O when ``train``;
    stratum midpoints (deterministic) when not.

    Example:
        >>> from methods.fields.volume1d import Volume1DField
        >>> field = Volume1DField(profile="wall"); rays, near, far = field.canonical_rays(1)
        >>> out = OursUnbiased(n_samples=8).render(field, rays, near, far, train=True,
        ...                                        generator=torch.Generator().manual_seed(0))
        >>> bool(((out.extras["t"] > 3.97) & (out.extras["t"] < 4.13)).all())  # all in the slab
        True
    """

    name = "ours_unbiased"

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
        src = self._source(field, rays, near, far, train=train, generator=generator)
        edges, levels = stratified_fractions(
            len(rays),
            self.n_samples,
            jitter=train,
            generator=generator,
            dtype=near.dtype,
            device=near.device,
        )
        t = src.place(levels)
        y_edges = edges * src.y_max[:, None]
        active = src.y_max > EMPTY_RAY_OPACITY
        _, rgb, evals = _colour_at(field, rays, t, active)
        colour = stratified_in_y(y_edges, rgb)
        depth = stratified_in_y(y_edges, t[..., None])[:, 0]
        return self._out(src, colour, depth, evals, rays, t, levels * src.y_max[:, None])


class OursHierarchical(OpacityInversion):
    """RVS as a hierarchical sampler: fine samples at differentiable opacity quantiles.

    Coarse: ``n_density`` density-only samples make a piecewise-linear density spline (always the
    spline, even when the field has an exact optical depth: this is the proposal the paper
    trains end to end). Fine: ``n_samples`` strata of equal coarse opacity, edges
    e_i = O_c^{-1}(i·y_max/n), one sample t_i = O_c^{-1}(Y_i) per stratum (Y_i uniform in it when
    ``train``, the centre otherwise). Positions and edges carry the IFT gradient through the
    coarse densities, so the proposal learns from the rendering loss alone (no auxiliary
    proposal loss). Choice of estimator: the field is evaluated (density and colour) at the fine
    samples and composited by NeRF quadrature, α_i = 1 - exp(-σ(t_i)·δ_i), with the
    importance-corrected interval length δ_i = ΔΛ_c,i / σ_c(t_i) (ΔΛ_c,i the coarse optical depth
    of stratum i, σ_c the coarse spline density; σ_c clamped below by SIGMA_FLOOR and δ_i capped
    by the stratum's length e_{i+1} - e_i). Where the field agrees with its coarse spline this is
    exactly α_i = 1 - e^{-ΔΛ_c,i}, i.e. w_i = Δy_i (the stratified estimator in opacity space);
    where it does not, σ/σ_c corrects the stratum's opacity. The plain geometric length
    e_{i+1} - e_i would be wrong for a stratum that straddles empty space between two surfaces
    (its length then includes the gap, and the sample's density is applied across it). Space
    outside [e_0, e_n] (no coarse opacity) contributes nothing.
    """

    name = "ours_hierarchical"

    def __init__(
        self,
        n_samples: int = 32,
        n_density: int = 64,
        bisection_tol: float = BISECTION_TOL,
        knot_jitter: bool = True,
        n_refine: int = 0,
    ):
        super().__init__(
            n_samples,
            n_density,
            use_exact=False,
            bisection_tol=bisection_tol,
            knot_jitter=knot_jitter,
            n_refine=n_refine,
        )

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
        src = self._source(field, rays, near, far, train=train, generator=generator)
        n = self.n_samples
        edges, levels = stratified_fractions(
            len(rays), n, jitter=train, generator=generator, dtype=near.dtype, device=near.device
        )
        t_all = src.place(torch.cat([edges, levels], -1))
        t_edges, t = t_all[:, : n + 1], t_all[:, n + 1 :]
        active = src.y_max > EMPTY_RAY_OPACITY
        sigma, rgb, evals = _colour_at(field, rays, t, active)
        tau_edges = levels_to_tau(edges, src.lam_far)
        sigma_coarse = spline_density(src.knots_t, src.knots_sigma, t).clamp_min(SIGMA_FLOOR)
        deltas = torch.minimum(
            (tau_edges[:, 1:] - tau_edges[:, :-1]) / sigma_coarse, t_edges[:, 1:] - t_edges[:, :-1]
        )
        weights, _, _ = render_weights(sigma, deltas)
        out = self._out(
            src,
            accumulate(weights, rgb),
            accumulate(weights, t[..., None])[:, 0],
            evals,
            rays,
            t,
            levels * src.y_max[:, None],
        )
        out.opacity = accumulate(weights)
        out.extras.update(
            {
                "t_edges": t_edges,
                "weights": weights,
                "knots_t": src.knots_t,
                "coarse_opacity": src.y_max,
            }
        )
        return out


__all__ = [
    "EMPTY_RAY_OPACITY",
    "spline_knots",
    "refine_knots",
    "OpacitySource",
    "OpacityInversion",
    "OursTrapezoid",
    "OursUnbiased",
    "OursHierarchical",
]
