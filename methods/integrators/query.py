"""Evaluate a field at sample points along rays, skipping space the field declares empty.

This is the only place integrators evaluate a field; it counts every evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor

from nvsbench.methods.rays import Rays


@dataclass
class FieldSamples:
    sigma: Tensor  # [n_rays, n_samples]
    rgb: Tensor | None  # [n_rays, n_samples, 3] or None (density only)
    density_evals: int
    color_evals: int


def query_field(field, rays: Rays, t: Tensor, *, color: bool = True) -> FieldSamples:
    """Evaluate ``field`` at ``rays.at(t)``.

    Args:
        field: a :class:`~methods.fields.base.Field`.
        rays: ``n_rays`` rays.
        t: ``[n_rays, n_samples]`` ray parameters.
        color: if False only ``field.density`` is called.

    Points where ``field.occupied(x)`` is False get σ = 0 and rgb = 0 without being
    evaluated, and are not counted (``occupied`` returning None: every point is evaluated).
    """
    x = rays.at(t)  # [n_rays, n_samples, 3]
    shape = t.shape
    flat_x = x.reshape(-1, 3)
    mask = field.occupied(flat_x)
    if mask is not None and bool(mask.all()):
        mask = None
    if mask is not None:
        # index_select / index_copy rather than indexing / index_put: the same values and
        # gradients (the indices are unique), faster on the CPU (docs/design.md §11)
        idx = mask.nonzero(as_tuple=True)[0]
        flat_x = flat_x.index_select(0, idx)
    n_eval = flat_x.shape[0]
    if color:
        d = rays.directions[:, None, :].expand(x.shape).reshape(-1, 3)
        if mask is not None:
            d = d.index_select(0, idx)
        sigma, rgb = field(flat_x, d)
    else:
        sigma, rgb = field.density(flat_x), None
    if mask is not None:
        sigma = sigma.new_zeros(mask.shape[0]).index_copy(0, idx, sigma)
        if rgb is not None:
            rgb = rgb.new_zeros(mask.shape[0], 3).index_copy(0, idx, rgb)
    sigma = sigma.reshape(shape)
    if rgb is not None:
        rgb = rgb.reshape(*shape, 3)
    return FieldSamples(sigma, rgb, n_eval, n_eval if color else 0)


__all__ = ["FieldSamples", "query_field"]
