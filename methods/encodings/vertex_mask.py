"""Live-vertex masks of a grid (pruning, empty-space skipping) and their morphology.

A vertex mask is bool ``[Rx, Ry, Rz]``; the voxels it makes occupied, bool ``[Rx-1, Ry-1, Rz-1]``
(a voxel is occupied when any of its 8 corners is live, so a voxel with no live corner
interpolates to exactly 0).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nvsbench.methods.numerics.interpolation import (
    as_resolution,
    check_unit_points,
    inside_unit_box,
    upsample_grid,
)


def voxel_mask_from_vertices(vertex_mask: Tensor) -> Tensor:
    """Bool ``[Rx, Ry, Rz]`` vertex mask → bool ``[Rx-1, Ry-1, Rz-1]``: a voxel is occupied when
    any of its 8 corners is (so a voxel whose corners are all off interpolates to exactly 0)."""
    if vertex_mask.dim() != 3:
        raise ValueError(f"vertex_mask must be [Rx, Ry, Rz], got {tuple(vertex_mask.shape)}")
    v = vertex_mask.bool()
    v = v[:-1] | v[1:]  # any over the 2 × 2 × 2 corners, one axis at a time
    v = v[:, :-1] | v[:, 1:]
    return v[:, :, :-1] | v[:, :, 1:]


def vertex_mask_from_voxels(voxel_mask: Tensor) -> Tensor:
    """Bool ``[Rx-1, Ry-1, Rz-1]`` voxel mask → bool ``[Rx, Ry, Rz]``: vertices of any occupied
    voxel (the inverse direction of :func:`voxel_mask_from_vertices`, a dilation)."""
    v = voxel_mask.bool()
    for axis in range(3):  # any over the (up to) 2 × 2 × 2 voxels around a vertex, axis by axis
        v = v.movedim(axis, 0)
        empty = torch.zeros_like(v[:1])
        v = torch.cat([empty, v, empty])
        v = (v[:-1] | v[1:]).movedim(0, axis)
    return v


def dilate_vertex_mask(vertex_mask: Tensor, voxels: int = 1) -> Tensor:
    """Grow a bool vertex mask ``[Rx, Ry, Rz]`` by ``voxels`` voxels (each step: every vertex of
    a voxel that has a live corner becomes live)."""
    for _ in range(int(voxels)):
        vertex_mask = vertex_mask_from_voxels(voxel_mask_from_vertices(vertex_mask))
    return vertex_mask


def lookup_voxels(voxel_mask: Tensor, u: Tensor) -> Tensor:
    """Bool ``[...]``: the voxel of ``voxel_mask`` ``[Vx, Vy, Vz]`` containing each normalised
    point ``u`` ``[..., 3]`` is set; False outside the unit cube."""
    check_unit_points(u)
    vres = voxel_mask.shape
    scale = u.new_tensor(vres)
    idx = torch.minimum((u.clamp(0.0, 1.0) * scale).floor(), scale - 1.0).long()
    flat = (idx[..., 0] * vres[1] + idx[..., 1]) * vres[2] + idx[..., 2]
    return voxel_mask.reshape(-1)[flat] & inside_unit_box(u)


class VertexMask(nn.Module):
    """Which vertices of a grid are live (pruning / empty-space masks), and the voxels they
    make occupied.

    A field multiplies its non-negative vertex densities by :attr:`vertex` before interpolating,
    so a voxel whose 8 corners are all off has σ ≡ 0; :meth:`occupied` is False exactly there
    (and outside the box), so integrators may skip those points without changing the result.

    Buffers: ``vertex`` bool ``[Rx, Ry, Rz]``, ``voxel`` bool ``[Rx-1, Ry-1, Rz-1]``.
    """

    def __init__(self, resolution):
        super().__init__()
        res = as_resolution(resolution)
        self.register_buffer("vertex", torch.ones(res, dtype=torch.bool))
        self.register_buffer("voxel", torch.ones(tuple(r - 1 for r in res), dtype=torch.bool))
        self._padded: Tensor | None = None
        self._all_on = True

    @property
    def all_on(self) -> bool:
        return self._all_on

    def _load_from_state_dict(self, *args, **kwargs):
        super()._load_from_state_dict(*args, **kwargs)
        self._padded = None  # caches derived from the loaded buffers
        self._all_on = bool(self.vertex.all())

    @torch.no_grad()
    def set(self, vertex_mask: Tensor) -> None:
        if vertex_mask.shape != self.vertex.shape:
            raise ValueError(
                f"vertex_mask must be {tuple(self.vertex.shape)}, got {tuple(vertex_mask.shape)}"
            )
        self.vertex = vertex_mask.to(device=self.vertex.device, dtype=torch.bool).contiguous()
        self.voxel = voxel_mask_from_vertices(self.vertex)
        self._padded = None
        self._all_on = bool(self.vertex.all())

    def _padded_voxels(self) -> Tensor:
        """``voxel`` with one layer of padding per side, flattened: the low side False (outside
        the box), the high side a copy of the last layer, so the box's closed upper faces read
        their voxel (points just beyond them also read True: conservative, σ is 0 there)."""
        if self._padded is None or self._padded.device != self.voxel.device:
            p = F.pad(self.voxel[None, None].float(), (0, 1, 0, 1, 0, 1), mode="replicate")
            self._padded = (F.pad(p, (1, 0, 1, 0, 1, 0))[0, 0] > 0).reshape(-1)
        return self._padded

    @torch.no_grad()
    def upsample(self, resolution) -> None:
        """Resample to ``resolution``: a new vertex is live when any old vertex its trilinear
        value depends on is live (so masked-then-upsampled values are 0 where it is off)."""
        new = upsample_grid(self.vertex.to(torch.float32)[None], resolution)[0] > 0
        self.vertex = torch.ones_like(new)  # shape change before set()'s check
        self.set(new)

    @torch.no_grad()
    def prune(self, vertex_sigma: Tensor, threshold: float, dilation: int = 1) -> None:
        """Switch off live vertices whose σ and all neighbours' σ (within ``dilation`` voxels)
        are below ``threshold``; ``vertex_sigma`` ``[Rx, Ry, Rz]``."""
        keep = dilate_vertex_mask(vertex_sigma >= threshold, dilation)
        self.set(keep & self.vertex)

    def masked(self, values: Tensor) -> Tensor:
        """``values`` ``[..., Rx, Ry, Rz]`` with dead vertices zeroed (gradient 0 there too);
        ``values`` itself while every vertex is live."""
        return values if self._all_on else values * self.vertex.to(values.dtype)

    def occupied(self, u: Tensor) -> Tensor:
        """Bool ``[...]`` for normalised points ``u`` ``[..., 3]``: False below the box's lower
        faces, beyond the upper faces by more than a voxel, and in voxels with no live corner
        (σ ≡ 0 there); the same as :func:`lookup_voxels` inside the box (tested)."""
        vx, vy, vz = self.voxel.shape
        # One padding voxel below: index = floor(u * V) + 1, clamped into the padded grid.
        p = torch.addcmul(torch.ones_like(u), u, u.new_tensor([vx, vy, vz]))
        i = torch.minimum(p.clamp_min(0.0), u.new_tensor([vx + 1, vy + 1, vz + 1])).long()
        flat = (i[..., 0] * (vy + 2) + i[..., 1]) * (vz + 2) + i[..., 2]
        return self._padded_voxels()[flat]

    def fraction_live(self) -> float:
        return float(self.voxel.float().mean())


__all__ = [
    "VertexMask",
    "dilate_vertex_mask",
    "lookup_voxels",
    "vertex_mask_from_voxels",
    "voxel_mask_from_vertices",
]
