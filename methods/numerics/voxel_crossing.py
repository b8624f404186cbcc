"""Rays through a vertex grid: their unit-box coordinates and their grid-plane crossings.

What: the ray parameters at which rays cross the x-, y- and z-planes of a grid's vertices (box
faces included), per axis, and the rays in the box's unit coordinates. Why: between two
consecutive crossings a ray stays in one voxel (or outside the box), where a trilinear density
is a cubic along it; the grid fields' exact optical depth (:mod:`methods.fields.
grid_optical_depth`) builds its segments from these crossings. Invariant: each plane is
crossed at most once, at a parameter ≥ 0 (crossings behind the origin and planes a ray is
parallel to are placed at 0). Pure numerics (docs/design.md §5).
"""

from __future__ import annotations

import torch
from torch import Tensor

from nvsbench.methods.rays import Rays


def unit_rays(rays: Rays, aabb: Tensor) -> Tensor:
    """``[n, 6]``: each ray's origin and direction in the box's unit coordinates, side by side
    (one row gather serves a point's 6 reads)."""
    lo, ext = aabb[0], aabb[1] - aabb[0]
    return torch.cat([(rays.origins - lo) / ext, rays.directions / ext], 1)


def axis_crossings(rays: Rays, aabb: Tensor, resolution) -> list[Tensor]:
    """Ray parameters of the crossings with each axis's grid planes, unsorted: one ``[n_rays,
    R]`` tensor per axis (plane ``i`` of ``R`` in column ``i``, so monotone along each row),
    clamped to ≥ 0; planes a ray is parallel to are placed at 0."""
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


__all__ = ["axis_crossings", "unit_rays"]
