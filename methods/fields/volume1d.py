"""A 1D volume profile (``scenes.volumes1d``) as a :class:`Field` along the x axis.

The one field that reads a scene module: its parameters are the profile's knots, and its exact
colour is the scene's closed form (docs/design.md §2).

Density and colour depend on ``x[..., 0]`` only, so on the canonical ray (origin 0, direction +x)
the ray parameter t is x[..., 0]. The knot densities and colours are ``nn.Parameter`` s, so
gradients of any integrator's colour with respect to them can be compared with the gradient of
the exact (closed-form) colour, :meth:`Volume1DField.exact`.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from nvsbench.methods.fields.base import ClosedFormRayOpticalDepth, Field
from nvsbench.methods.numerics.spline import invert_spline
from nvsbench.methods.rays import Rays
from nvsbench.scenes.volumes1d import (
    Profile1D,
    color_1d,
    density_1d,
    exact_render,
    load_profile,
    optical_depth_1d,
)


class Volume1DField(Field):
    """Piecewise-linear density and colour in x, with exact optical depth and its inverse.

    Args:
        aabb: scene box (default: the knot span in x, [-1, 1] in y and z).
        profile: a :class:`Profile1D` or the name of one in ``configs/volume1d``.
        dtype: parameter dtype (float64 by default: this field is a numerical reference).
        closed_form_inverse: Λ along rays (:meth:`optical_depth_along`) is inverted by
            :meth:`invert_optical_depth` (closed form, the piecewise-quadratic Λ); False: by
            bisection on Λ (to compare the two solvers).
    """

    def __init__(
        self,
        aabb=None,
        *,
        profile: Profile1D | str = "fog",
        dtype=torch.float64,
        closed_form_inverse: bool = True,
    ):
        if isinstance(profile, str):
            profile = load_profile(profile)
        if aabb is None:
            aabb = [[profile.near, -1.0, -1.0], [profile.far, 1.0, 1.0]]
        super().__init__(aabb)
        self.profile = profile
        t, sigma, rgb = profile.tensors(dtype=dtype)
        self.register_buffer("t_knots", t)
        self.sigma = nn.Parameter(sigma)
        self.rgb = nn.Parameter(rgb)
        self.closed_form_inverse = bool(closed_form_inverse)

    @property
    def near(self) -> float:
        return self.profile.near

    @property
    def far(self) -> float:
        return self.profile.far

    def canonical_rays(self, n_rays: int = 1) -> tuple[Rays, Tensor, Tensor]:
        """``(rays, near [n], far [n])`` for ``n_rays`` copies of the ray origin 0, direction +x."""
        kw = {"dtype": self.t_knots.dtype, "device": self.t_knots.device}
        o = torch.zeros(n_rays, 3, **kw)
        d = torch.zeros(n_rays, 3, **kw)
        d[:, 0] = 1.0
        near = torch.full((n_rays,), self.near, **kw)
        return Rays(o, d), near, torch.full((n_rays,), self.far, **kw)

    def density(self, x: Tensor) -> Tensor:
        return density_1d(self.t_knots, self.sigma, x[..., 0])

    def forward(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        t = x[..., 0]
        return density_1d(self.t_knots, self.sigma, t), color_1d(self.t_knots, self.rgb, t)

    def _ray_x(self, rays: Rays) -> tuple[Tensor, Tensor]:
        dx = rays.directions[:, 0]
        if not bool((dx > 0).all()):
            raise ValueError("Volume1DField: rays.directions[:, 0] must be > 0 (rays along +x)")
        return rays.origins[:, 0], dx

    def optical_depth(self, rays: Rays, t: Tensor) -> Tensor:
        """Exact Λ(t) ``[n_rays, n]`` from the ray origin (for x-directed rays)."""
        ox, dx = self._ray_x(rays)
        u = ox[:, None] + t * dx[:, None]
        lam = optical_depth_1d(self.t_knots, self.sigma, u)
        lam0 = optical_depth_1d(self.t_knots, self.sigma, ox)
        return (lam - lam0[:, None]) / dx[:, None]

    def optical_depth_along(self, rays: Rays) -> ClosedFormRayOpticalDepth:
        """Λ along ``rays`` and its inverse (closed form or bisection, ``closed_form_inverse``):
        the :class:`~methods.fields.base.ExactOpticalDepth` capability."""
        return ClosedFormRayOpticalDepth(self, rays, closed_form_inverse=self.closed_form_inverse)

    def invert_optical_depth(self, rays: Rays, tau: Tensor, near: Tensor, far: Tensor) -> Tensor:
        """t ``[n_rays, m]`` with Λ(t) - Λ(near) = τ (closed form; no gradient)."""
        ox, dx = self._ray_x(rays)
        with torch.no_grad():
            u_near = ox + near * dx
            lam_near = optical_depth_1d(self.t_knots, self.sigma, u_near)
            lam0 = optical_depth_1d(self.t_knots, self.sigma, ox)
            # Λ in x is the spline Λ_x; along the ray Λ(t) = (Λ_x(o + t d) - Λ_x(o)) / d_x.
            target = (lam_near - lam0)[:, None] / dx[:, None] + tau
            tau_x = target * dx[:, None] + lam0[:, None]
            kt = self.t_knots[None].expand(len(rays), -1)
            ks = self.sigma.detach()[None].expand(len(rays), -1)
            u = invert_spline(kt, ks, tau_x)
            t = (u - ox[:, None]) / dx[:, None]
            return torch.minimum(torch.maximum(t, near[:, None]), far[:, None])

    def exact(self) -> tuple[Tensor, Tensor, Tensor]:
        """Exact ``(C [3], opacity [], depth [])`` on [near, far], differentiable."""
        return exact_render(self.t_knots, self.sigma, self.rgb)


__all__ = ["Volume1DField"]
