"""Where the opacity-inversion integrators (``opacity_inversion.py``) get O along the rays
(:class:`OpacitySource`, chosen once per render):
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
"""

from __future__ import annotations

import torch
from torch import Tensor

from nvsbench.methods.fields.base import ExactOpticalDepth
from nvsbench.methods.integrators.estimators import stratified_fractions
from nvsbench.methods.integrators.inversion import SIGMA_FLOOR, attach_ift_gradient, levels_to_tau
from nvsbench.methods.integrators.query import query_field
from nvsbench.methods.numerics.spline import invert_spline, spline_density, spline_optical_depth
from nvsbench.methods.rays import Rays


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
