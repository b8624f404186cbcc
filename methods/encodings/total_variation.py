"""Total variation of vertex grids (Plenoxels' TV, squared form)."""

from __future__ import annotations

from torch import Tensor

from nvsbench.methods.numerics.interpolation import check_grid


def total_variation(grid: Tensor, voxel_mask: Tensor | None = None) -> Tensor:
    """Mean squared difference between neighbouring vertices (Plenoxels' TV, squared form).

    Args:
        grid: ``[C, Rx, Ry, Rz]``.
        voxel_mask: optional bool ``[Rx-1, Ry-1, Rz-1]``: only differences at the lower corner of
            occupied voxels count (pruned space is not regularised).

    Returns:
        scalar: ``mean over (vertex, channel) of Σ_axis (g[v + e_axis] - g[v])²``.
    """
    check_grid(grid)
    dx = (grid[:, 1:, :-1, :-1] - grid[:, :-1, :-1, :-1]).square()
    dy = (grid[:, :-1, 1:, :-1] - grid[:, :-1, :-1, :-1]).square()
    dz = (grid[:, :-1, :-1, 1:] - grid[:, :-1, :-1, :-1]).square()
    tv = dx + dy + dz  # [C, Rx-1, Ry-1, Rz-1]
    if voxel_mask is None:
        return tv.mean()
    m = voxel_mask.to(tv.dtype)
    return (tv * m).sum() / (m.sum() * grid.shape[0]).clamp_min(1.0)


__all__ = ["total_variation"]
