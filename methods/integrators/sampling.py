"""Inverse-CDF sampling from piecewise-constant weights (NeRF's hierarchical sampling).

Pure functions on tensors. The pdf is constant inside each bin [edges_i, edges_{i+1}) with mass
proportional to ``weights_i``; samples are the inverse CDF at stratified levels
u_j = (j + r_j) / n, r_j ~ U[0, 1) when jittering (training) and r_j = 1/2 otherwise, so
evaluation is deterministic.
"""

from __future__ import annotations

import torch
from torch import Tensor

# Rays whose total weight is below this get a uniform pdf over [near, far] instead of 0/0 (an
# empty coarse pass carries no information about where to look).
EMPTY_WEIGHT_TOTAL = 1e-12


def stratified_levels(
    shape: tuple[int, int], *, jitter: bool, generator=None, dtype=None, device=None
) -> Tensor:
    """Levels ``[n_rays, n]`` in (0, 1): one per stratum [j/n, (j+1)/n), jittered or centred."""
    n_rays, n = shape
    j = torch.arange(n, dtype=dtype, device=device)
    if jitter:
        r = torch.rand((n_rays, n), generator=generator, dtype=dtype, device="cpu").to(device)
    else:
        r = torch.full((n_rays, n), 0.5, dtype=dtype, device=device)
    return (j + r) / n


def sample_pdf(
    edges: Tensor,
    weights: Tensor,
    n_samples: int,
    *,
    jitter: bool,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Draw ``n_samples`` sorted samples per ray from a piecewise-constant pdf (no gradient).

    Args:
        edges: ``[n_rays, n_bins + 1]`` increasing bin edges.
        weights: ``[n_rays, n_bins]`` non-negative bin masses (need not sum to 1).
        n_samples: samples per ray.
        jitter: stratified random levels (training); False: stratum centres (deterministic).

    Returns:
        ``[n_rays, n_samples]`` sample positions, sorted, detached.

    Example:
        >>> e = torch.tensor([[0.0, 1.0, 2.0]]); w = torch.tensor([[0.0, 1.0]])
        >>> sample_pdf(e, w, 2, jitter=False)      # all mass in the second bin
        tensor([[1.2500, 1.7500]])
    """
    if (
        edges.ndim != 2
        or weights.ndim != 2
        or edges.shape != (weights.shape[0], weights.shape[1] + 1)
    ):
        raise ValueError(
            f"edges must be [n_rays, n_bins + 1] and weights [n_rays, n_bins]; got "
            f"{tuple(edges.shape)}, {tuple(weights.shape)}"
        )
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    with torch.no_grad():
        edges, w = edges.detach(), weights.detach().clamp_min(0.0)
        total = w.sum(-1, keepdim=True)
        empty = total <= EMPTY_WEIGHT_TOTAL
        w = torch.where(empty, torch.ones_like(w), w)
        cdf = torch.cumsum(w, -1) / w.sum(-1, keepdim=True)
        cdf = torch.cat([torch.zeros_like(cdf[:, :1]), cdf], -1)
        cdf[:, -1] = 1.0
        u = stratified_levels(
            (w.shape[0], n_samples),
            jitter=jitter,
            generator=generator,
            dtype=w.dtype,
            device=w.device,
        )
        # Bin i with cdf_i <= u < cdf_{i+1}; zero-mass bins are never chosen (right=True).
        i = torch.searchsorted(cdf.contiguous(), u.contiguous(), right=True) - 1
        i = i.clamp(0, w.shape[-1] - 1)
        c0, c1 = cdf.gather(-1, i), cdf.gather(-1, i + 1)
        e0, e1 = edges.gather(-1, i), edges.gather(-1, i + 1)
        frac = ((u - c0) / (c1 - c0).clamp_min(torch.finfo(w.dtype).tiny)).clamp(0.0, 1.0)
        return e0 + (e1 - e0) * frac


__all__ = ["EMPTY_WEIGHT_TOTAL", "stratified_levels", "sample_pdf"]
