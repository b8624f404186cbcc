"""References for the grid fields' exact optical depth (tests only).

What: a dense route to the same Λ and inverse as :class:`~methods.fields.grid_optical_depth.
GridOpticalDepth` (every crossing segment, 2-point Gauss–Legendre, the inverse's cubic from 4
interior samples), composite Simpson, and the structure spread to a row for every ray. Why:
the production structure is checked against routes that share none of its selection, sorting
or cubics. Invariant: nothing in ``methods/`` imports this module.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from nvsbench.methods.fields.base import RayOpticalDepth
from nvsbench.methods.fields.grid_cubics import invert_in_segments
from nvsbench.methods.fields.grid_optical_depth import GridOpticalDepth
from nvsbench.methods.numerics.interpolation import gather_rows, inside_unit_box, trilinear
from nvsbench.methods.numerics.voxel_crossing import axis_crossings
from nvsbench.methods.rays import Rays

# 2-point Gauss–Legendre on [-1, 1]: nodes ±1/√3, weights 1 — exact for polynomials of degree 3.
GL_NODE = 1.0 / math.sqrt(3.0)

# Interior sample positions (fractions of a segment) used to recover the cubic σ on it; interior
# so that a segment outside the box, touching a box face at an end, reads σ = 0 everywhere.
CUBIC_NODES = (0.125, 0.375, 0.625, 0.875)


def grid_sigma(vertex_sigma: Tensor, aabb: Tensor, x: Tensor) -> Tensor:
    """σ at world points ``x`` ``[..., 3]``: trilinear in the box, 0 outside → ``[...]``."""
    u = (x - aabb[0]) / (aabb[1] - aabb[0])
    sigma = trilinear(vertex_sigma[None], u)[..., 0]
    return torch.where(inside_unit_box(u), sigma, torch.zeros_like(sigma))


def voxel_crossings(rays: Rays, aabb: Tensor, resolution) -> Tensor:
    """Sorted ray parameters ``[n_rays, Rx + Ry + Rz + 1]`` of all grid-plane crossings, ≥ 0.
    Entry 0 is the origin; crossings behind it, and those of planes a ray is parallel to, are
    at 0: they only create zero-length segments."""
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


class DenseGridOpticalDepth(RayOpticalDepth):
    """Λ over every segment between consecutive grid-plane crossings (``m = Rx + Ry + Rz``),
    each integrated by 2-point Gauss–Legendre (exact for cubics); the inverse recovers each
    segment's cubic from 4 interior samples. σ comes from the field (``density`` is None)."""

    def __init__(self, vertex_sigma: Tensor, aabb: Tensor, rays: Rays):
        super().__init__(rays)
        self.vertex_sigma, self.aabb = vertex_sigma, aabb.to(vertex_sigma)
        s = voxel_crossings(rays, self.aabb, vertex_sigma.shape)
        a, b = s[:, :-1].contiguous(), s[:, 1:].contiguous()
        o, d = rays.origins[:, None, :], rays.directions[:, None, :]
        mid = o + (0.5 * (a + b))[..., None] * d
        skip = (b <= a) | ~inside_unit_box((mid - self.aabb[0]) / (self.aabb[1] - self.aabb[0]))
        seg = gl2_integral(vertex_sigma, self.aabb, o, d, a, b, skip)
        self.start, self.end = a, b
        self.cum = torch.cat([seg.new_zeros(seg.shape[0], 1), torch.cumsum(seg, dim=1)], dim=1)

    @property
    def segments(self) -> int:
        return self.start.shape[1]

    def _segment_of(self, t: Tensor):
        k = torch.searchsorted(self.start, t.detach().contiguous(), right=True) - 1
        k = k.clamp(0, self.start.shape[1] - 1)
        return k, torch.gather(self.start, 1, k), torch.gather(self.end, 1, k)

    def _lam(self, vertex_sigma: Tensor, cum: Tensor, t: Tensor) -> Tensor:
        k, a_k, e_k = self._segment_of(t)
        o, d = self.rays.origins[:, None, :], self.rays.directions[:, None, :]
        b_k = torch.minimum(e_k, t)
        return torch.gather(cum, 1, k) + gl2_integral(vertex_sigma, self.aabb, o, d, a_k, b_k)

    def __call__(self, t: Tensor) -> Tensor:
        return self._lam(self.vertex_sigma, self.cum, t.clamp_min(0.0))

    @torch.no_grad()
    def invert(self, tau: Tensor, near: Tensor, far: Tensor) -> Tensor:
        vertex_sigma, cum = self.vertex_sigma.detach(), self.cum.detach()
        near_t = near.to(cum.dtype)[:, None].clamp_min(0.0)
        tau = tau + self._lam(vertex_sigma, cum, near_t)  # from the origin on
        j = torch.searchsorted(cum[:, 1:].contiguous(), tau.contiguous(), right=False)
        j = j.clamp(0, self.start.shape[1] - 1)
        a, b = torch.gather(self.start, 1, j), torch.gather(self.end, 1, j)
        length = b - a
        dtype = a.dtype
        nodes = torch.tensor(CUBIC_NODES, dtype=dtype)
        vander = nodes[:, None] ** torch.arange(4, dtype=dtype)
        o, d = self.rays.origins[:, None, None, :], self.rays.directions[:, None, None, :]
        x = o + (a[..., None] + nodes * length[..., None])[..., None] * d
        sol = torch.linalg.solve(vander, grid_sigma(vertex_sigma, self.aabb, x)[..., None])
        u = invert_in_segments(sol[..., 0].unbind(-1), length, tau - torch.gather(cum, 1, j), tau)
        t = a + u * length
        t = torch.where(tau > cum[:, -1:], far[:, None].expand_as(t), t)
        return torch.minimum(torch.maximum(t, near[:, None]), far[:, None])


def grid_optical_depth(vertex_sigma: Tensor, aabb: Tensor, rays: Rays, t: Tensor) -> Tensor:
    """Λ(t) by one :class:`GridOpticalDepth` (one query)."""
    return GridOpticalDepth(vertex_sigma, aabb, rays)(t)


@torch.no_grad()
def invert_grid_optical_depth(vertex_sigma, aabb, rays, tau, near, far) -> Tensor:
    """:meth:`GridOpticalDepth.invert` by one structure."""
    return GridOpticalDepth(vertex_sigma, aabb, rays).invert(tau, near, far)


def whole_structure(od: GridOpticalDepth) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``(start, end, cum, cubics [n, m, 4])`` with a row for every ray: the built rows, or the
    live rows spread out (the others: the origin's segment, padding at the last crossing, cum
    0, the zero cubic, what the build gives a ray without a kept segment)."""
    b = od._built
    if b.rows is None:
        return b.start, b.end, b.cum, gather_rows(b.coef.coef, b.coef.slot)
    n, m = b.last.shape[0], b.start.shape[1]
    start = b.last[:, None].expand(n, m).clone()
    start[:, 0] = 0.0
    zero_row = b.coef.coef.shape[0] - 1
    slot = b.coef.slot.new_full((n, m), zero_row).index_copy(0, b.rows, b.coef.slot)
    return (
        start.index_copy(0, b.rows, b.start),
        start.index_copy(0, b.rows, b.end),
        b.cum.new_zeros(n, m + 1).index_copy(0, b.rows, b.cum),
        gather_rows(b.coef.coef, slot),
    )


def simpson_optical_depth(
    vertex_sigma: Tensor, aabb: Tensor, rays: Rays, t: Tensor, n_points: int = 20001
) -> Tensor:
    """Composite Simpson on ``n_points`` (odd) points per query over the part of [0, t] inside
    the box (σ jumps at the box faces, which Simpson would smear), found by a per-ray slab
    test independent of the grid crossings."""
    if n_points % 2 == 0:
        raise ValueError(f"simpson needs an odd number of points, got {n_points}")
    aabb = aabb.to(t)
    u = torch.linspace(0.0, 1.0, n_points, dtype=t.dtype, device=t.device)
    w = torch.ones(n_points, dtype=t.dtype, device=t.device)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    out = torch.zeros_like(t)
    for i in range(t.shape[0]):
        o, d = rays.origins[i].tolist(), rays.directions[i].tolist()
        lo, hi = 0.0, math.inf
        for axis in range(3):
            a0, a1 = aabb[0, axis].item(), aabb[1, axis].item()
            if d[axis] == 0.0:
                if not a0 <= o[axis] <= a1:
                    lo, hi = 1.0, 0.0
                continue
            s0, s1 = sorted(((a0 - o[axis]) / d[axis], (a1 - o[axis]) / d[axis]))
            lo, hi = max(lo, s0), min(hi, s1)
        for q in range(t.shape[1]):
            end = min(hi, t[i, q].item())
            if end <= lo:
                continue
            s = lo + u * (end - lo)
            x = rays.origins[i] + s[:, None] * rays.directions[i]
            sigma = trilinear(vertex_sigma[None], (x - aabb[0]) / (aabb[1] - aabb[0]))[:, 0]
            out[i, q] = (w * sigma).sum() * (end - lo) / (3.0 * (n_points - 1))
    return out
