"""Opacity-inversion integrators: reparameterized volume sampling (RVS).

Morozov, Rakitin, Desheulin, Vetrov, Struminsky, "Differentiable Rendering with Reparameterized
Volume Sampling" (AISTATS 2024, arXiv 2302.10970). The rendering integral is rewritten in opacity
space, C = ∫_0^{y_max} c(O^{-1}(y)) dy with y_max = O(t_far), so colour is needed only at a few
opacity quantiles t = O^{-1}(y). Sample positions are differentiable: they carry the
implicit-function gradient (:func:`methods.integrators.inversion.attach_ift_gradient`), and
y_max carries ∂O/∂Φ directly.

Where O comes from (:class:`OpacitySource`, chosen once per render):
  * :class:`ExactOpacity`: the field's exact optical depth, when it implements
    :class:`~methods.fields.base.ExactOpticalDepth` (``optical_depth_along(rays)`` builds Λ
    along the rays once; it serves the ends, the inversion and the samples); the IFT needs
    σ(t) at the samples, only when gradients are on: from that structure where it holds σ
    (:meth:`~methods.fields.base.RayOpticalDepth.density`; the grids), else one density
    evaluation per sample;
  * :class:`SplineOpacity` otherwise: a piecewise-linear density spline through
    ``n_density`` density-only samples at knots on [near, far] (exact Λ of the spline,
    closed-form inversion, :mod:`methods.numerics.spline`). The end knots sit at near and
    far; in training the interior knots are stratified (knot k uniform in
    [near + (k - ½)h, near + (k + ½)h], h = (far - near)/(K - 1)), so that, as with NeRF's
    stratified quadrature, the field is supervised everywhere along the ray and not only at K
    fixed depths; at test time they are equally spaced.

Rays with y_max exactly 0 (nothing along them, e.g. all points outside ``occupied``) get colour 0
without any colour evaluation; their depth is 0.
"""

from __future__ import annotations

import torch
from torch import Tensor

from nvsbench.methods.fields.base import CapabilityError, ExactOpticalDepth
from nvsbench.methods.integrators.base import Integrator, RenderOut
from nvsbench.methods.integrators.compositing import accumulate, render_weights
from nvsbench.methods.integrators.estimators import (
    stratified_fractions,
    stratified_in_y,
    trapezoid_fractions,
    trapezoid_in_y,
)
from nvsbench.methods.integrators.inversion import SIGMA_FLOOR, attach_ift_gradient, levels_to_tau
from nvsbench.methods.integrators.query import query_field
from nvsbench.methods.numerics.spline import invert_spline, spline_density, spline_optical_depth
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
    derivative at these knots, trained worse and slower: docs/design.md §11.)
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


def _check_bounds(rays: Rays, near: Tensor, far: Tensor) -> None:
    if near.shape != (len(rays),) or far.shape != near.shape:
        raise ValueError(
            f"near/far must be [n_rays={len(rays)}], got {tuple(near.shape)}, {tuple(far.shape)}"
        )


class OpacitySource:
    """O along each ray: Λ relative to ``near``, its total, inversion and the IFT gradient.

    Two kinds, chosen once per render by :meth:`OpacityInversion._source`:
    :class:`ExactOpacity` (the field's :class:`~methods.fields.base.ExactOpticalDepth`) and
    :class:`SplineOpacity` (a density spline through density-only samples). Subclasses set
    ``lam_far`` ``[n_rays]`` and implement :meth:`lam`, :meth:`invert` and :meth:`sigma`.

    Attributes:
        density_evals: density evaluations spent so far (knots, IFT denominators).
        optical_depth_calls: queries of an exact optical depth (0 for the spline).
        exact: whether O is the field's exact opacity.
        sigma_floor: density below which :meth:`place` damps the IFT's 1/σ
            (:func:`~methods.integrators.inversion.regularised_inverse_density`; 0: plain 1/σ);
            set by the integrator that builds the source.
    """

    exact: bool = False
    sigma_floor: float = SIGMA_FLOOR

    def __init__(self, field, rays: Rays, near: Tensor, far: Tensor):
        _check_bounds(rays, near, far)
        self.field, self.rays, self.near, self.far = field, rays, near, far
        self.density_evals = 0
        self.optical_depth_calls = 0
        self.lam_far: Tensor

    @property
    def y_max(self) -> Tensor:
        """Opacity of the whole ray ``[n_rays]`` (differentiable)."""
        return -torch.expm1(-self.lam_far)

    def lam(self, t: Tensor) -> Tensor:
        """Λ(t) - Λ(near) ``[n_rays, m]``, differentiable in the field's parameters."""
        raise NotImplementedError

    def invert(self, tau: Tensor) -> Tensor:
        """t ``[n_rays, m]`` with Λ(t) - Λ(near) = τ (no gradient)."""
        raise NotImplementedError

    def sigma(self, t: Tensor) -> Tensor:
        """σ(t) ``[n_rays, m]`` of this source, detached (for the IFT denominator)."""
        raise NotImplementedError

    def sigma_with_graph(self, t: Tensor, field_sigma: Tensor) -> Tensor:
        """σ(t) ``[n_rays, m]`` as this source's Λ integrates it, with its graph to the density
        parameters; ``field_sigma`` is the field's own σ at ``t`` (evaluated, with gradient,
        by the caller)."""
        raise NotImplementedError

    def lam_and_sigma(self, t: Tensor) -> tuple[Tensor, Tensor]:
        """``(self.lam(t), self.sigma(t))``, what the IFT gradient reads at the samples."""
        return self.lam(t), self.sigma(t)

    def invert_and_read(self, tau: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``t = invert(tau)`` (detached ``tau``) and :meth:`lam_and_sigma` at it, what
        :meth:`place` needs for the IFT gradient; a source may take both from one lookup."""
        t0 = self.invert(tau)
        return (t0, *self.lam_and_sigma(t0.detach()))

    def place(self, frac: Tensor) -> Tensor:
        """Differentiable samples t = O^{-1}(frac·y_max) ``[n_rays, m]``."""
        tau = levels_to_tau(frac, self.lam_far)
        if not _needs_grad(self.field, tau):
            return self.invert(tau.detach())
        t0, lam, sigma = self.invert_and_read(tau.detach())
        return attach_ift_gradient(t0, lam, tau, sigma, floor=self.sigma_floor)


class ExactOpacity(OpacitySource):
    """O from the field's exact optical depth (``field`` implements
    :class:`~methods.fields.base.ExactOpticalDepth`), built once along the rays; inverted by
    the field's inverse. The IFT needs σ at the samples, only when gradients are on: the
    structure's own σ where it has one (the grids' cubics), else one density evaluation per
    sample."""

    exact = True

    def __init__(self, field: ExactOpticalDepth, rays: Rays, near: Tensor, far: Tensor):
        super().__init__(field, rays, near, far)
        self.along = field.optical_depth_along(rays)
        ends = self.along(torch.stack([near, far], dim=-1))
        self.lam_near = ends[:, 0]
        self.lam_far = ends[:, 1] - self.lam_near
        self.optical_depth_calls += 1

    def lam(self, t: Tensor) -> Tensor:
        self.optical_depth_calls += 1
        return self.along(t) - self.lam_near[:, None]

    def invert(self, tau: Tensor) -> Tensor:
        with torch.no_grad():
            return self.along.invert(tau.detach(), self.near, self.far).detach()

    def sigma(self, t: Tensor) -> Tensor:
        with torch.no_grad():
            return self._field_sigma(t, self.along.density(t))

    def _field_sigma(self, t: Tensor, sigma: Tensor | None) -> Tensor:
        """``sigma``, the structure's own σ at ``t``, where it holds one; else the field's."""
        if sigma is not None:
            return sigma
        with torch.no_grad():
            s = query_field(self.field, self.rays, t, color=False)
        self.density_evals += s.density_evals
        return s.sigma

    def lam_and_sigma(self, t: Tensor) -> tuple[Tensor, Tensor]:
        self.optical_depth_calls += 1
        lam, sigma = self.along.with_density(t)
        return lam - self.lam_near[:, None], self._field_sigma(t, sigma)

    def invert_and_read(self, tau: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """From one call (:meth:`~methods.fields.base.RayOpticalDepth.invert_with_density`,
        the same values): a structure may reuse the inverse's lookups and Λ(near)."""
        t0, lam, sigma = self.along.invert_with_density(
            tau, self.near, self.far, lam_near=self.lam_near.detach()
        )
        self.optical_depth_calls += 1
        return t0, lam - self.lam_near[:, None], self._field_sigma(t0, sigma)

    def sigma_with_graph(self, t: Tensor, field_sigma: Tensor) -> Tensor:
        return field_sigma  # Λ is the exact integral of the field's own σ


class SplineOpacity(OpacitySource):
    """O of a piecewise-linear density spline through ``n_density`` density-only samples
    (exact Λ of the spline, closed-form inversion; module docstring).

    Args:
        n_density: knots K of the density spline.
        jitter: stratify the spline's interior knots (training); False: equally spaced.
        generator: random source of the jitter.
        n_refine: extra knots at opacity quantiles of the first spline (:func:`refine_knots`);
            the spline then runs through all n_density + n_refine knots.

    Attributes:
        knots_t, knots_sigma: ``[n_rays, K]`` the spline's knots and their densities.
    """

    def __init__(
        self,
        field,
        rays: Rays,
        near: Tensor,
        far: Tensor,
        *,
        n_density: int,
        jitter: bool = False,
        generator: torch.Generator | None = None,
        n_refine: int = 0,
    ):
        super().__init__(field, rays, near, far)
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

    def lam(self, t: Tensor) -> Tensor:
        return spline_optical_depth(self.knots_t, self.knots_sigma, t)

    def invert(self, tau: Tensor) -> Tensor:
        return invert_spline(self.knots_t, self.knots_sigma, tau)

    def sigma(self, t: Tensor) -> Tensor:
        with torch.no_grad():
            return spline_density(self.knots_t, self.knots_sigma, t)

    def sigma_with_graph(self, t: Tensor, field_sigma: Tensor) -> Tensor:
        # Λ integrates the spline: σ between knots, its gradient through the knot densities
        return spline_density(self.knots_t, self.knots_sigma, t)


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
    s = query_field(field, rays.index(idx), t.index_select(0, idx))  # unique rows: as t[idx]
    return sigma.index_copy(0, idx, s.sigma), rgb.index_copy(0, idx, s.rgb), s.density_evals


class OpacityInversion(Integrator):
    """Base of the RVS integrators: ``n_samples`` colour evaluations per ray.

    Args:
        n_samples: colour evaluations per ray (n).
        n_density: knots K of the density spline when the field has no exact optical depth.
        use_exact: None = the field's exact optical depth when it implements
            :class:`~methods.fields.base.ExactOpticalDepth`, else the spline; False forces the
            spline; True requires the exact optical depth (a :class:`CapabilityError` naming
            the field and the integrator otherwise).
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
        self.use_exact = use_exact
        self.knot_jitter = knot_jitter

    def missing_capabilities(self, field) -> list[str]:
        if self.use_exact and not isinstance(field, ExactOpticalDepth):
            return [ExactOpticalDepth.__name__]
        return []

    def uses_exact(self, field) -> bool:
        """Whether a render of ``field`` takes its exact opacity (checked once per render)."""
        has = isinstance(field, ExactOpticalDepth)
        if self.use_exact and not has:
            raise CapabilityError(
                field,
                self.name,
                "ExactOpticalDepth (closed-form optical depth along rays and its inverse)",
                "set use_exact to null or false to build opacity from a density spline",
            )
        return has if self.use_exact is None else bool(self.use_exact)

    def _spline_source(
        self, field, rays, near, far, *, train: bool, generator: torch.Generator | None
    ) -> SplineOpacity:
        return SplineOpacity(
            field,
            rays,
            near,
            far,
            n_density=self.n_density,
            jitter=train and self.knot_jitter,
            generator=generator,
            n_refine=self.n_refine,
        )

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
        exact = self.uses_exact(field)
        near, far = field.ray_bounds(rays, near, far)
        if exact:
            src = ExactOpacity(field, rays, near, far)
        else:
            src = self._spline_source(field, rays, near, far, train=train, generator=generator)
        src.sigma_floor = self.sigma_floor
        return src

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
        >>> from nvsbench.methods.fields.volume1d import Volume1DField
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
        knot_jitter: bool = True,
        n_refine: int = 0,
    ):
        if n_samples < 2:
            raise ValueError(f"ours_trapezoid: n_samples must be >= 2, got {n_samples}")
        super().__init__(n_samples, n_density, use_exact, knot_jitter, n_refine)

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
        >>> from nvsbench.methods.fields.volume1d import Volume1DField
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
        knot_jitter: bool = True,
        n_refine: int = 0,
    ):
        super().__init__(
            n_samples, n_density, use_exact=False, knot_jitter=knot_jitter, n_refine=n_refine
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
        near, far = field.ray_bounds(rays, near, far)
        src = self._spline_source(field, rays, near, far, train=train, generator=generator)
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
    "ExactOpacity",
    "SplineOpacity",
    "OpacityInversion",
    "OursTrapezoid",
    "OursUnbiased",
    "OursHierarchical",
]
