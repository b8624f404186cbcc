"""NeRF's hierarchical sampling (Mildenhall et al. 2020, §5.2) with one field for both passes.

Coarse pass: ``n_coarse`` stratified samples, quadrature weights w_i = T_i α_i. Fine pass:
``n_fine`` samples drawn from the piecewise-constant pdf of the (detached) coarse weights by
inverse CDF (:func:`methods.integrators.sampling.sample_pdf`); the union of coarse and fine
samples, sorted, is composited, each sample standing for the interval between the midpoints to
its neighbours (the first starts at ``near``, the last ends at ``far``). Because the same field
serves both passes (as in mip-NeRF), the coarse evaluations are reused in the union rather than
recomputed: the cost is ``n_coarse + n_fine`` evaluations per ray. The coarse colour is returned
in ``RenderOut.aux_rgb`` so the trainer supervises it, as NeRF does.
"""

from __future__ import annotations

import torch
from torch import Tensor

from nvsbench.methods.integrators.base import Integrator, RenderOut
from nvsbench.methods.integrators.compositing import accumulate, render_weights, stratified_bins
from nvsbench.methods.integrators.query import query_field
from nvsbench.methods.integrators.sampling import sample_pdf
from nvsbench.methods.rays import Rays


def midpoint_intervals(t: Tensor, near: Tensor, far: Tensor) -> Tensor:
    """Lengths ``[n_rays, n]`` of the intervals that sorted samples ``t`` ``[n_rays, n]`` stand
    for: edges at midpoints between neighbours, ``near`` and ``far`` at the ends.

    Example:
        >>> t = torch.tensor([[1.0, 2.0, 4.0]])
        >>> midpoint_intervals(t, torch.zeros(1), torch.full((1,), 5.0))
        tensor([[1.5000, 1.5000, 2.0000]])
    """
    if t.ndim != 2 or near.shape != t.shape[:1] or far.shape != near.shape:
        raise ValueError(f"t must be [n_rays, n], near/far [n_rays]; got {tuple(t.shape)}")
    mids = 0.5 * (t[:, 1:] + t[:, :-1])
    edges = torch.cat([near[:, None], mids, far[:, None]], -1)
    return edges[:, 1:] - edges[:, :-1]


class Hierarchical(Integrator):
    """Coarse ``n_coarse`` stratified + fine ``n_fine`` importance samples (same field).

    Args:
        n_coarse, n_fine: samples of each pass; or, instead of both,
        n_color: the total budget, split as n_coarse = max(min_coarse, round(coarse_fraction ·
            n_color)) (at most n_color), n_fine = n_color - n_coarse.
    """

    name = "hierarchical"

    def __init__(
        self,
        n_coarse: int | None = None,
        n_fine: int | None = None,
        *,
        n_color: int | None = None,
        coarse_fraction: float = 1.0 / 3.0,
        min_coarse: int = 2,
    ):
        if n_color is not None:
            if n_coarse is not None or n_fine is not None:
                raise ValueError("hierarchical: give n_color or (n_coarse, n_fine), not both")
            n_coarse = min(int(n_color), max(int(min_coarse), round(coarse_fraction * n_color)))
            n_fine = int(n_color) - n_coarse
        if n_coarse is None or n_fine is None:
            raise ValueError("hierarchical: give n_color or both n_coarse and n_fine")
        if n_coarse < 1 or n_fine < 0:
            raise ValueError(
                f"hierarchical: need n_coarse >= 1, n_fine >= 0; got {n_coarse}, {n_fine}"
            )
        self.n_coarse, self.n_fine = int(n_coarse), int(n_fine)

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
        t0, t1, tc = stratified_bins(near, far, self.n_coarse, jitter=train, generator=generator)
        coarse = query_field(field, rays, tc)
        wc, _, _ = render_weights(coarse.sigma, t1 - t0)
        coarse_rgb = accumulate(wc, coarse.rgb)
        density_evals, color_evals = coarse.density_evals, coarse.color_evals
        if self.n_fine > 0:
            edges = torch.cat([t0, t1[:, -1:]], -1)
            tf = sample_pdf(edges, wc, self.n_fine, jitter=train, generator=generator)
            fine = query_field(field, rays, tf)
            t_all, order = torch.sort(torch.cat([tc, tf], -1), -1)
            sigma = torch.cat([coarse.sigma, fine.sigma], -1).gather(-1, order)
            rgb = torch.cat([coarse.rgb, fine.rgb], -2).gather(
                -2, order[..., None].expand(*order.shape, 3)
            )
            density_evals += fine.density_evals
            color_evals += fine.color_evals
        else:
            t_all, sigma, rgb = tc, coarse.sigma, coarse.rgb
        weights, _, _ = render_weights(sigma, midpoint_intervals(t_all, near, far))
        return RenderOut(
            rgb=accumulate(weights, rgb),
            opacity=accumulate(weights),
            depth=accumulate(weights, t_all[..., None])[..., 0],
            density_evals=density_evals,
            color_evals=color_evals,
            n_rays=len(rays),
            aux_rgb=[coarse_rgb],
            aux_opacity=[accumulate(wc)],
            extras={"t": t_all, "weights": weights, "t_coarse": tc, "weights_coarse": wc},
        )


__all__ = ["Hierarchical", "midpoint_intervals"]
