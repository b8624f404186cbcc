"""NeRF's stratified quadrature (Mildenhall et al. 2020, eq. 3)."""

from __future__ import annotations

import torch
from torch import Tensor

from nvsbench.methods.integrators.base import Integrator, RenderOut
from nvsbench.methods.integrators.compositing import accumulate, render_weights, stratified_bins
from nvsbench.methods.integrators.query import query_field
from nvsbench.methods.rays import Rays


class Quadrature(Integrator):
    """``n_samples`` stratified samples per ray; C ≈ Σ T_i α_i c_i."""

    name = "quadrature"

    def __init__(self, n_samples: int = 64):
        if n_samples < 1:
            raise ValueError(f"quadrature: n_samples must be >= 1, got {n_samples}")
        self.n_samples = n_samples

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
        t0, t1, t = stratified_bins(near, far, self.n_samples, jitter=train, generator=generator)
        s = query_field(field, rays, t)
        weights, _, _ = render_weights(s.sigma, t1 - t0)
        return RenderOut(
            rgb=accumulate(weights, s.rgb),
            opacity=accumulate(weights),
            depth=accumulate(weights, t[..., None])[..., 0],
            density_evals=s.density_evals,
            color_evals=s.color_evals,
            n_rays=len(rays),
            extras={"t": t, "weights": weights},
        )
