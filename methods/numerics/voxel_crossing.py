"""Rays through a vertex grid: plane crossings and the exact integral of a trilinear density.

The density ``σ(x) = trilinear(v)(x)`` inside the box (zero outside) with vertex values ``v``.
Inside one voxel a trilinear polynomial restricted to a ray ``x = o + s d`` is a cubic in ``s``;
between two consecutive crossings of the ray with the grid planes (x-, y- and z-planes of all
vertices, box faces included) the ray stays in one voxel or outside the box, so 2-point
Gauss–Legendre per crossing segment (exact for cubics) integrates σ exactly, up to rounding.
Crossings per ray: ``Rx + Ry + Rz`` (each plane is crossed at most once) plus the origin.

Pure numerics (docs/design.md §5), used by the grid fields' exact optical depth
(:mod:`methods.fields.grid_optical_depth`).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from nvsbench.methods.numerics.interpolation import inside_unit_box, trilinear
from nvsbench.methods.rays import Rays

# 2-point Gauss–Legendre on [-1, 1]: nodes ±1/√3, weights 1 — exact for polynomials of degree 3.
GL_NODE = 1.0 / math.sqrt(3.0)


def grid_sigma(vertex_sigma: Tensor, aabb: Tensor, x: Tensor) -> Tensor:
    """σ at world points ``x`` ``[..., 3]``: trilinear in the box, 0 outside → ``[...]``."""
    u = (x - aabb[0]) / (aabb[1] - aabb[0])
    sigma = trilinear(vertex_sigma[None], u)[..., 0]
    return torch.where(inside_unit_box(u), sigma, torch.zeros_like(sigma))


def axis_crossings(rays: Rays, aabb: Tensor, resolution) -> list[Tensor]:
    """Ray parameters of the crossings with each axis's grid planes, unsorted: one ``[n_rays,
    R]`` tensor per axis (plane ``i`` of ``R`` in column ``i``, so monotone along each row),
    clamped to ≥ 0; planes a ray is parallel to are placed at 0. :func:`voxel_crossings` sorts
    them; the grids' sparse optical depth selects the ones inside the box first."""
    o, d = rays.origins, rays.directions
    parts = []
    for axis, r in enumerate(resolution):
        planes = torch.linspace(0.0, 1.0, r, dtype=o.dtype, device=o.device)
        planes = aabb[0, axis] + planes * (aabb[1, axis] - aabb[0, axis])
        da = d[:, axis : axis + 1]
        parallel = da == 0
        s = (planes[None] - o[:, axis : axis + 1]) / torch.where(parallel, torch.ones_like(da), da)
        s = torch.where(parallel, torch.zeros_like(s), s)
        parts.append(s.clamp_min(0.0))
    return parts


def voxel_crossings(rays: Rays, aabb: Tensor, resolution) -> Tensor:
    """Sorted ray parameters ``[n_rays, Rx + Ry + Rz + 1]`` of all grid-plane crossings, ≥ 0.

    Entry 0 is the origin (s = 0). Crossings behind the origin, and those of planes a ray is
    parallel to, are placed at 0: they only create zero-length segments.
    """
    zero = rays.origins.new_zeros(rays.origins.shape[0], 1)
    return torch.sort(
        torch.cat([zero, *axis_crossings(rays, aabb, resolution)], dim=1), dim=1
    ).values


def gl2_integral(vertex_sigma, aabb, o, d, a, b, skip=None):
    """∫_a^b σ(o + s d) ds by 2-point Gauss–Legendre; ``o, d`` ``[n, 1, 3]``, ``a, b`` ``[n, m]``.
    ``skip`` (bool ``[n, m]``) marks intervals known to integrate to 0 (not evaluated)."""
    mid, half = 0.5 * (a + b), 0.5 * (b - a)
    nodes = torch.stack([mid - GL_NODE * half, mid + GL_NODE * half], dim=-1)  # [n, m, 2]
    if skip is None:
        x = o[:, :, None, :] + nodes[..., None] * d[:, :, None, :]
        return half * grid_sigma(vertex_sigma, aabb, x).sum(dim=-1)
    keep = (~skip).nonzero(as_tuple=True)
    x = o[keep[0], 0][:, None, :] + nodes[keep][..., None] * d[keep[0], 0][:, None, :]
    vals = half[keep] * grid_sigma(vertex_sigma, aabb, x).sum(dim=-1)
    return half.new_zeros(half.shape).index_put(keep, vals)


__all__ = ["GL_NODE", "axis_crossings", "gl2_integral", "grid_sigma", "voxel_crossings"]
