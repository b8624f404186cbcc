"""Estimators of C = ∫_0^{y_max} c(O^{-1}(y)) dy from values at opacity levels (docs/design.md §5).

Pure functions on tensors: the integrand is known at levels y (its argument in opacity space), so
the rendering integral is a 1D integral on [0, y_max] of a bounded function.
"""

from __future__ import annotations

import torch
from torch import Tensor

from nvsbench.methods.integrators.sampling import stratified_levels


def _check(y: Tensor, values: Tensor, extra: int, name: str) -> None:
    if y.ndim != 2 or values.ndim != 3 or y.shape != (values.shape[0], values.shape[1] + extra):
        want = "[n_rays, n]" if extra == 0 else "[n_rays, n + 1]"
        raise ValueError(
            f"{name}: y must be {want} and values [n_rays, n, c]; got {tuple(y.shape)}, "
            f"{tuple(values.shape)}"
        )


def trapezoid_in_y(y: Tensor, values: Tensor) -> Tensor:
    """Σ_j (y_{j+1} - y_j)·(v_j + v_{j+1}) / 2 ``[n_rays, c]``.

    Args:
        y: ``[n_rays, n]`` increasing levels (y_0 = 0, y_{n-1} = y_max for the full integral).
        values: ``[n_rays, n, c]`` integrand at those levels.

    Example:
        >>> y = torch.tensor([[0.0, 0.5, 1.0]]); v = torch.tensor([[[0.0], [0.5], [1.0]]])
        >>> trapezoid_in_y(y, v)          # ∫_0^1 y dy
        tensor([[0.5000]])
    """
    _check(y, values, 0, "trapezoid_in_y")
    dy = (y[:, 1:] - y[:, :-1])[..., None]
    return (dy * 0.5 * (values[:, 1:] + values[:, :-1])).sum(-2)


def stratified_in_y(y_edges: Tensor, values: Tensor) -> Tensor:
    """Σ_i (y_{i+1} - y_i)·v_i ``[n_rays, c]``, v_i the integrand at a level in stratum i.

    Unbiased for ∫ v dy when the level in stratum i is uniform on [y_i, y_{i+1}].

    Args:
        y_edges: ``[n_rays, n + 1]`` stratum edges.
        values: ``[n_rays, n, c]``.

    Example:
        >>> e = torch.tensor([[0.0, 0.5, 1.0]]); v = torch.tensor([[[0.25], [0.75]]])
        >>> stratified_in_y(e, v)         # midpoints of ∫_0^1 y dy
        tensor([[0.5000]])
    """
    _check(y_edges, values, 1, "stratified_in_y")
    dy = (y_edges[:, 1:] - y_edges[:, :-1])[..., None]
    return (dy * values).sum(-2)


def trapezoid_fractions(n_rays: int, n: int, *, dtype=None, device=None) -> Tensor:
    """Levels j/(n-1), j = 0..n-1 ``[n_rays, n]`` (fractions of y_max) for the trapezoid."""
    if n < 2:
        raise ValueError(f"the trapezoid needs n >= 2 levels, got {n}")
    f = torch.linspace(0.0, 1.0, n, dtype=dtype, device=device)
    return f[None].expand(n_rays, n)


def stratified_fractions(
    n_rays: int, n: int, *, jitter: bool, generator=None, dtype=None, device=None
) -> tuple[Tensor, Tensor]:
    """``(edges [n_rays, n + 1], levels [n_rays, n])`` as fractions of y_max: edges i/n and one
    level per stratum (uniform when ``jitter``, the stratum centre otherwise)."""
    if n < 1:
        raise ValueError(f"the stratified estimator needs n >= 1 levels, got {n}")
    edges = torch.linspace(0.0, 1.0, n + 1, dtype=dtype, device=device)[None].expand(n_rays, -1)
    levels = stratified_levels(
        (n_rays, n), jitter=jitter, generator=generator, dtype=dtype, device=device
    )
    return edges, levels


__all__ = ["trapezoid_in_y", "stratified_in_y", "trapezoid_fractions", "stratified_fractions"]
