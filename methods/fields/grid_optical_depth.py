"""Exact optical depth of a dense grid of non-negative vertex densities (docs/design.md §5).

The density is ``σ(x) = trilinear(v)(x)`` inside the box (zero outside) with vertex values
``v ≥ 0``, a cubic along a ray inside each voxel. Shared by every grid field that
interpolates activated vertex values (ours_grid, Plenoxels, DVGO configured
activate-then-interpolate), which gain the :class:`~methods.fields.base.ExactOpticalDepth`
capability from :class:`ExactGridOpticalDepth`.

    Λ(t) = ∫_0^t σ(o + s d) ds = cum_k + ∫_{start_k}^{min(t, end_k)} σ

over the segments between consecutive grid-plane crossings (:mod:`methods.numerics.
voxel_crossing`), of which only those in a voxel with a non-zero corner are kept (sparse:
a first pass over the planes of blocks of 8³ voxels finds each ray's stretch through blocks
with such a voxel; only the crossings in it are sorted, flat, by one sort of integer keys
over all rays, and empty space there costs one midpoint test per segment and nothing else);
``k`` is the last kept segment starting at or before ``t`` (``searchsorted``) and ``cum_k`` the
sum of the kept segments before it. Each kept segment's cubic is read once from its voxel's 8
corners (:func:`segment_cubics`): Λ inside it is its antiderivative, σ its value, and the inverse
(:meth:`GridOpticalDepth.invert`: ``searchsorted`` on the cumulative Λ, then the quartic
Λ(s) = τ by safeguarded Newton with a bisection fallback) reads no grid value at all.

The dense reference (``sparse=False``, for tests) keeps every segment, integrates each by
2-point Gauss–Legendre (exact for cubics) and recovers the inverse's cubic from 4 interior
samples: a second, independent route to the same numbers.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from nvsbench.methods.encodings.vertex_mask import voxel_mask_from_vertices
from nvsbench.methods.fields.base import RayOpticalDepth
from nvsbench.methods.numerics import interpolation
from nvsbench.methods.numerics.interpolation import (
    gather_rows,
    inside_unit_box,
    take_rows,
    trilinear,
)
from nvsbench.methods.numerics.voxel_crossing import (
    axis_crossings,
    gl2_integral,
    grid_sigma,
    voxel_crossings,
)
from nvsbench.methods.rays import Rays

# Interior sample positions (fractions of a segment) used to recover the cubic σ on it; interior
# so that a segment outside the box, touching a box face at an end, reads σ = 0 everywhere.
CUBIC_NODES = (0.125, 0.375, 0.625, 0.875)

# Safeguarded Newton for the quartic Λ(s) = τ inside one segment: stop when the residual is
# below INVERT_TOL · max(1, τ) (or below a few ulps of the dtype, whichever is larger) or after
# INVERT_MAX_ITERS iterations (bisection alone would need ~52 to reach float64 resolution).
INVERT_TOL = 1e-12
INVERT_ULPS = 8.0
INVERT_MAX_ITERS = 60

# Crossings within this margin (relative to 1 + the box exit's t) of a ray's stretch inside the
# box are candidates for kept segments too, so that rounding at a box face never drops one.
BOX_MARGIN = 1e-4

# Blocks of BLOCK³ voxels: a first pass over the block planes (every BLOCK-th grid plane) finds
# each ray's stretch through blocks with an occupied voxel, and only the grid-plane crossings
# in it are sorted and tested (most rays cross few occupied blocks, many none).
BLOCK = 8


def _check_rays_t(rays: Rays, t: Tensor, name: str = "t") -> None:
    n = rays.origins.shape[0]
    if t.dim() != 2 or t.shape[0] != n:
        raise ValueError(f"{name} must be [n_rays={n}, n], got {tuple(t.shape)}")


def _check_vertex_sigma(vertex_sigma: Tensor) -> None:
    if vertex_sigma.dim() != 3 or min(vertex_sigma.shape) < 2:
        raise ValueError(
            f"vertex_sigma must be [Rx, Ry, Rz] non-negative vertex densities, "
            f"got {tuple(vertex_sigma.shape)}"
        )


def nonzero_voxels(vertex_sigma: Tensor) -> Tensor:
    """Bool ``[Rx-1, Ry-1, Rz-1]``: voxels with a non-zero corner. With non-negative vertex
    values a voxel whose 8 corners are 0 has σ ≡ 0 (trilinear weights times zeros), so it is
    exactly empty whatever mask or activation made it so."""
    return voxel_mask_from_vertices(vertex_sigma.detach() > 0)


def _box_candidates(
    rays: Rays, aabb: Tensor, occupied: Tensor
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The grid-plane crossings a kept segment can start or end at, flat: every crossing
    (:func:`~methods.numerics.voxel_crossing.axis_crossings`, the very values the dense
    reference sorts) in the ray's stretch through occupied blocks (:func:`_occupied_stretch`,
    widened by ``BOX_MARGIN`` against rounding at its ends), sorted by ray, then along it.

    Args:
        occupied: bool ``[Rx-1, Ry-1, Rz-1]``, the voxels a kept segment can lie in.

    Returns ``t`` ``[N]``, its ray ``[N]`` (non-decreasing), the candidates per ray ``[n]``
    and each ray's last crossing ``[n]`` (the dense list's last entry). Being all crossings
    in an interval, a ray's candidates are a contiguous run of its dense sorted list, so
    consecutive candidates bound the same segments the dense list has there; the stretch
    holds every kept segment, and its ends may add segments outside the box or in empty
    voxels, which the midpoint test rejects as it would in the dense list.
    """
    resolution = tuple(r + 1 for r in occupied.shape)
    parts = axis_crossings(rays, aabb, resolution)
    d = rays.directions
    n = d.shape[0]
    t_in, t_out = d.new_zeros(n), d.new_full((n,), math.inf)
    ends = []
    for axis, s in enumerate(parts):
        # the slab of a plane-parallel axis does not bound t (outside it the test rejects all)
        parallel = d[:, axis] == 0
        f0, f1 = s[:, 0], s[:, -1]
        t_in = torch.where(parallel, t_in, torch.maximum(t_in, torch.minimum(f0, f1)))
        t_out = torch.where(parallel, t_out, torch.minimum(t_out, torch.maximum(f0, f1)))
        ends.append(torch.maximum(f0, f1))  # a row is monotone: its largest entry is an end
    last = torch.maximum(torch.maximum(ends[0], ends[1]), ends[2])  # ≥ 0: the origin's 0 below
    margin = BOX_MARGIN * (1.0 + t_out)  # finite: a unit direction has a non-zero component
    lo, hi = _occupied_stretch(parts, rays, aabb, occupied, t_in - margin, t_out + margin)
    return *_select_sorted(parts, lo - margin, hi + margin), last


def _on_numpy(x: Tensor) -> bool:
    """Whether the build's passes over candidates run on numpy views of ``x``'s arrays
    (:func:`~methods.numerics.interpolation.on_numpy`, the one switch: on the CPU, where
    numpy's comparisons, selections and sorts of these flat arrays are faster than torch's,
    with the same values; tests switch it off to compare the two routes)."""
    return interpolation.on_numpy(x)


def _select_sorted(parts: list[Tensor], lo: Tensor, hi: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The entries of ``parts`` (``[n, R_axis]`` each) in ``[lo, hi]`` ``[n]``, flat and sorted
    by row, then by value: (values ``[N]``, row ``[N]``, entries per row ``[n]``). On the CPU
    in float32 by numpy (:func:`_select_sorted_numpy`, the same values)."""
    if _on_numpy(lo) and all(s.dtype == torch.float32 for s in (lo, hi, *parts)):
        return _select_sorted_numpy(parts, lo, hi)
    return _select_sorted_torch(parts, lo, hi)


def _select_sorted_torch(
    parts: list[Tensor], lo: Tensor, hi: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """:func:`_select_sorted` by torch operations (any device and dtype)."""
    rows = torch.arange(lo.shape[0], device=lo.device)
    t, ray, count = [], [], 0
    for s in parts:  # each axis's candidates flat, row-major (by ray); the sort interleaves them
        cand = (s >= lo[:, None]) & (s <= hi[:, None])
        t.append(s.masked_select(cand))
        per_row = cand.sum(dim=1)
        ray.append(rows.repeat_interleave(per_row))
        count = count + per_row
    return *_sort_by_ray(torch.cat(t), torch.cat(ray)), count


def block_mask(occupied: Tensor, block: int = BLOCK) -> Tensor:
    """Bool ``[ceil(Vx / block), …]``: the blocks of ``block``³ voxels (the last one along an
    axis may be thinner) with a voxel of ``occupied`` ``[Vx, Vy, Vz]`` dilated by one voxel
    (its 26 neighbours), so that a point rounded across a block face into the next block still
    finds the block it came from marked.

    The dilated block of voxels is a box, ``[block·b - 1, block·b + block]`` along each axis,
    so "any occupied voxel in it" reduces one axis at a time."""
    m = occupied.bool()
    for axis in range(3):
        m = m.movedim(axis, 0)
        v, nb = m.shape[0], -(-m.shape[0] // block)
        # one empty voxel before, and after up to a whole number of blocks plus one
        pad = m.new_zeros(1, *m.shape[1:])
        padded = torch.cat([pad, m, m.new_zeros(block * nb - v + 1, *m.shape[1:])])
        own = padded[1 : 1 + block * nb].reshape(nb, block, *m.shape[1:]).any(1)
        before = padded[0 : block * nb : block]  # voxel block·b - 1
        after = padded[block + 1 :: block]  # voxel block·b + block
        m = (own | before | after).movedim(0, axis)
    return m


def _occupied_stretch(
    parts: list[Tensor], rays: Rays, aabb: Tensor, occupied: Tensor, lo: Tensor, hi: Tensor
) -> tuple[Tensor, Tensor]:
    """Each ray's stretch ``[start, end]`` ``[n]`` through blocks of :data:`BLOCK`³ voxels
    that :func:`block_mask` marks, within ``[lo, hi]``; ``(inf, -inf)`` where it meets none.

    The block planes are every ``BLOCK``-th grid plane and the last, so their crossings are
    columns of ``parts`` (the same values), and a segment between consecutive ones lies in one
    block. A kept segment lies in a segment between consecutive block crossings, in an
    occupied voxel of that block: the block's midpoint test finds the block marked (a midpoint
    rounded across a face lands in a voxel next to that voxel, which the dilation marks), so
    the stretch holds every kept segment, and its ends are crossings themselves.
    """
    res = tuple(v + 1 for v in occupied.shape)
    marked = block_mask(occupied, BLOCK).reshape(-1)
    cols = [sorted(set(range(0, r, BLOCK)) | {r - 1}) for r in res]
    coarse = [
        s.index_select(1, torch.tensor(c, device=s.device))
        for s, c in zip(parts, cols, strict=True)
    ]
    t, t_ray, count = _select_sorted(coarse, lo, hi)
    a, b, ray = t[:-1], t[1:], t_ray[:-1]
    index, _ = _voxel_indices(rays, aabb, res, ray, 0.5 * (a + b), _drop_last(count, t_ray))
    blocks = tuple(-(-(r - 1) // BLOCK) for r in res)
    on_numpy = _on_numpy(a)  # then the indices are numpy arrays (see _voxel_indices)
    xp = np if on_numpy else torch
    flat = 0  # block indices are exact in floats (below 2^24 blocks)
    for i, nb in zip(index, blocks, strict=True):
        flat = flat * nb + xp.floor(i / BLOCK)
    if on_numpy:
        in_marked = torch.from_numpy(marked.numpy()[flat.astype(np.int64)])
    else:
        in_marked = marked.index_select(0, flat.long())
    live = (b > a) & (ray == t_ray[1:]) & in_marked
    n = lo.shape[0]
    start = lo.new_full((n,), math.inf).scatter_reduce_(
        0, ray, torch.where(live, a, math.inf), "amin"
    )
    end = lo.new_full((n,), -math.inf).scatter_reduce_(
        0, ray, torch.where(live, b, -math.inf), "amax"
    )
    return start, end


def _select_sorted_numpy(
    parts: list[Tensor], lo: Tensor, hi: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """:func:`_select_sorted` for float32 CPU tensors, in numpy: the same comparisons, the
    same selection in the same order and the same (ray, bits of t) keys as
    :func:`_select_sorted_torch` and :func:`_sort_by_ray`, so the same arrays. numpy's
    comparisons and boolean selection on these ``[n, R]`` arrays take about a third of
    torch's (``masked_select`` and ``repeat_interleave``): on a training batch of ours_grid
    (210,000 candidates out of 3 × 4096 × 65 crossings) 5.7 ms for select and sort, against
    10.2 ms."""
    lo_, hi_ = lo.detach().numpy()[:, None], hi.detach().numpy()[:, None]
    row_keys = np.arange(lo_.shape[0], dtype=np.int64) << 32
    keys, count = [], 0
    for s in parts:  # as in the torch version: each axis's candidates flat, by ray
        v = s.detach().numpy()
        cand = (v >= lo_) & (v <= hi_)
        bits = (v[cand] + np.float32(0.0)).view(np.int32).astype(np.int64)
        per_row = cand.sum(axis=1)
        keys.append(np.repeat(row_keys, per_row) | bits)
        count = count + per_row
    keys = np.sort(np.concatenate(keys), kind="stable")  # see _sort_by_ray
    t = (keys & 0xFFFFFFFF).astype(np.int32).view(np.float32)
    return torch.from_numpy(t), torch.from_numpy(keys >> 32), torch.from_numpy(count)


def _sort_by_ray(t: Tensor, ray: Tensor) -> tuple[Tensor, Tensor]:
    """``t`` ``[N]`` (≥ 0) and its ``ray`` ``[N]`` sorted by ray, then by ``t``."""
    if t.dtype == torch.float32:
        # one sort of int64 keys (ray, bits of t): the bits of a non-negative float order as
        # the float does (t + 0.0 turns -0.0 into +0.0). Only the sorted keys are needed
        # (torch.sort also computes the permutation), and any sort gives the same array. The
        # keys come as one ray-major run per axis, each ray's stretch of it monotone in t:
        # on the CPU numpy's stable sort (timsort, which merges such runs) takes 3.0 ms for
        # 210,000 keys of a training batch, its quicksort 14.9 ms and torch.sort ~6 ms.
        keys = (ray << 32) | (t + 0.0).view(torch.int32).to(torch.int64)
        if keys.device.type == "cpu":
            keys = torch.from_numpy(np.sort(keys.numpy(), kind="stable"))
        else:
            keys = torch.sort(keys).values
        return (keys & 0xFFFFFFFF).to(torch.int32).view(torch.float32), keys >> 32
    order = torch.argsort(t, stable=True)
    order = order.index_select(0, torch.argsort(ray.index_select(0, order), stable=True))
    return t.index_select(0, order), ray.index_select(0, order)


def _unit_rays(rays: Rays, aabb: Tensor) -> Tensor:
    """``[n, 6]``: each ray's origin and direction in the box's unit coordinates, side by side
    (one row gather serves the 6 per-point reads)."""
    lo, ext = aabb[0], aabb[1] - aabb[0]
    return torch.cat([(rays.origins - lo) / ext, rays.directions / ext], 1)


def _voxel_indices(rays: Rays, aabb: Tensor, res, ray: Tensor, t: Tensor, count=None):
    """The voxel of points ``t`` ``[N]`` on rays ``ray`` ``[N]``, axis by axis: its index along
    each axis (float, floored and clamped to the grid, so u = 1 belongs to the last voxel),
    and whether the point lies in the box. In the box's unit coordinates (the ray's, not the
    points', so one multiply-add per axis).

    On the CPU the results are numpy arrays, elsewhere tensors. The multiply-add is torch's
    ``addcmul`` on both (a fused multiply-add, rounded once, which numpy has no operation
    for), on contiguous columns of the rays' values, one per point; the comparisons, floor
    and clamp after it are the same IEEE operations in numpy, which runs them in about half of
    torch's time on these ``[N]`` arrays (210,000 candidates of a training batch: 4.3 -> 2.2
    ms). ``count`` ``[n]``: the points per ray, when ``ray`` is non-decreasing (then the rays'
    values are repeated rather than gathered, the same columns, ~3x faster)."""
    cols = _unit_rays(rays, aabb).t().contiguous()  # [6, n]
    on_numpy = _on_numpy(t)
    if on_numpy and count is not None:
        reps = count.numpy()
        cols = [torch.from_numpy(np.repeat(c, reps)) for c in cols.numpy()]
    else:
        cols = [c.index_select(0, ray) for c in cols]
    inside = np.ones(t.shape, dtype=bool) if on_numpy else torch.ones_like(t, dtype=torch.bool)
    index = []
    for axis, r in enumerate(res):
        u = torch.addcmul(cols[axis], t, cols[3 + axis])
        if on_numpy:
            u = u.numpy()
        inside &= (u >= 0.0) & (u <= 1.0)
        if on_numpy:
            i = np.floor(u * u.dtype.type(r - 1), out=u)
            index.append(np.clip(i, 0, r - 2, out=i))
        else:
            index.append((u * (r - 1)).floor_().clamp_(0, r - 2))
    return index, inside


def _drop_last(count: Tensor, ray: Tensor) -> Tensor:
    """``count`` ``[n]``, the entries per ray of the non-decreasing ``ray`` ``[N]``, for
    ``ray[:-1]`` (one fewer on the last entry's ray)."""
    if ray.shape[0] == 0:
        return count
    return count.index_add(0, ray[-1:], count.new_full((1,), -1))


def _kept_segments(
    occupied: Tensor, aabb: Tensor, rays: Rays, ray: Tensor, a: Tensor, b: Tensor, count=None
):
    """Bool ``[N]``: candidate segment ``[a, b]`` (of ray ``ray``) has non-zero length and its
    midpoint lies in the box, in a voxel of ``occupied`` (bool ``[Rx-1, Ry-1, Rz-1]``); and
    that voxel's index along each axis (3 float ``[N]``, meaningless where not kept). On the
    CPU by numpy after the multiply-add (see :func:`_voxel_indices`, and there for
    ``count``)."""
    res = tuple(v + 1 for v in occupied.shape)
    index, inside = _voxel_indices(rays, aabb, res, ray, 0.5 * (a + b), count)
    on_numpy = isinstance(inside, np.ndarray)
    # the flat index in int32 (exact below 2^31 voxels), one conversion per axis
    flat = 0
    for i, r in zip(index, res, strict=True):
        flat = flat * (r - 1) + (i.astype(np.int32) if on_numpy else i.to(torch.int32))
    if on_numpy:
        keep = (b.numpy() > a.numpy()) & inside & occupied.reshape(-1).numpy()[flat]
        return torch.from_numpy(keep), [torch.from_numpy(i) for i in index]
    keep = (b > a) & inside
    return keep & occupied.reshape(-1).index_select(0, flat), index


def segment_cubics(
    vertex_sigma: Tensor,
    aabb: Tensor,
    rays: Rays,
    ray: Tensor,
    index: list[Tensor],
    a: Tensor,
    b: Tensor,
) -> Tensor:
    """σ on segments as cubics in their own fraction u ∈ [0, 1]: ``[k, 4]`` coefficients
    (ascending powers) with σ(o + (a + u (b - a)) d) = Σ_p c_p u^p, differentiable in
    ``vertex_sigma`` (linear in the 8 corner values of each segment's voxel).

    Args:
        ray: ``[k]`` the ray of each segment; index: its voxel's index along x, y and z (3
            ``[k]``, integer-valued, float or int; the segment must lie in that voxel); a, b:
            ``[k]`` its ends.

    Trilinear interpolation is linear interpolation along x, then y, then z, and each voxel
    coordinate is linear along the ray, ξ(u) = ξ_a + u (ξ_b - ξ_a): interpolating along x gives
    4 linear polynomials in u, along y 2 quadratics, along z the cubic (:class:`_CornerCubic`).
    """
    res = vertex_sigma.shape
    od = _unit_rays(rays, aabb).index_select(0, ray)
    on_numpy = _on_numpy(od)
    if on_numpy:  # the same operations on numpy views (see _on_numpy)
        od, a, b = od.numpy(), a.detach().numpy(), b.detach().numpy()
        index = [i.numpy() for i in index]
        # an integer index enters the float arithmetic as torch's promotion does: cast first
        fidx = [i.astype(od.dtype, copy=False) for i in index]
    else:
        fidx = index
    corner = 0
    start, slope = [], []
    for axis in range(3):
        scale = res[axis] - 1
        o_a, d_a = od[:, axis], od[:, 3 + axis]
        xi_a = (o_a + a * d_a) * scale - fidx[axis]
        xi_b = (o_a + b * d_a) * scale - fidx[axis]
        start.append(xi_a)
        slope.append(xi_b - xi_a)
        i = index[axis].astype(np.int64) if on_numpy else index[axis].long()
        corner = corner * res[axis] + i
    if on_numpy:
        corner = torch.from_numpy(corner)
        start, slope = [torch.from_numpy(x) for x in start], [torch.from_numpy(x) for x in slope]
    ry, rz = res[1], res[2]
    offsets = torch.tensor(
        [dx * ry * rz + dy * rz + dz for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)],
        device=ray.device,
    )
    # [k, 8], (dx, dy, dz) row-major
    v = gather_rows(vertex_sigma.reshape(-1, 1), corner[:, None] + offsets).view(-1, 8)
    return _CornerCubic.apply(v, start[0], slope[0], start[1], slope[1], start[2], slope[2])


class _CornerCubic(torch.autograd.Function):
    """The cubic ``[k, 4]`` of each segment from its voxel's corner values ``v`` ``[k, 8]``
    ((dx, dy, dz) row-major) and its voxel coordinates ξ_a + u ξ' along x, y, z (``[k]``
    each; only ``v`` gets a gradient).

    The coefficients are linear in ``v``; the backward is the transposed chain written out,
    the very products and sums autograd forms from the forward (each intermediate's gradient
    is a sum of at most two terms, so their order does not matter and the gradient is the
    same to the bit), without the graph of ~40 small operations and the zero-filled
    gradients of its slices. Both work column by column (``[k]`` each) with the arithmetic
    operators only, so the same code runs on tensors and, on the CPU, on numpy views of them
    (:func:`_on_numpy`; the same IEEE operations; forward and backward for 67,000 segments
    3.4 -> 2.2 ms)."""

    @staticmethod
    def forward(ctx, v, xa, xs, ya, ys, za, zs):
        ctx.save_for_backward(xa, xs, ya, ys, za, zs)
        return _columns_op(_corner_cubic_columns, v, xa, xs, ya, ys, za, zs)

    @staticmethod
    def backward(ctx, grad):
        if torch.is_grad_enabled():  # a graph of the backward asked for: tensors only
            return _corner_cubic_grad_columns(grad, *ctx.saved_tensors), *(None,) * 6
        return _columns_op(_corner_cubic_grad_columns, grad, *ctx.saved_tensors), *(None,) * 6


def _columns_op(op, *tensors: Tensor) -> Tensor:
    """``op`` (arrays → a list of ``[k]`` columns) on ``tensors``, the columns stacked to
    ``[k, c]``: on numpy views on the CPU (:func:`_on_numpy`), else on the tensors."""
    if _on_numpy(tensors[0]):
        cols = op(*(t.detach().numpy() for t in tensors))
        return torch.from_numpy(np.stack(cols, axis=1))
    return torch.stack(op(*tensors), dim=1)


def _corner_cubic_columns(v, xa, xs, ya, ys, za, zs) -> list:
    """:class:`_CornerCubic`'s forward on arrays: the cubic's 4 coefficient columns."""
    # along x: e(u) = e0 + e1 u for the 4 (dy, dz) edges j = 2 dy + dz
    diff = [v[:, 4 + j] - v[:, j] for j in range(4)]
    e0 = [v[:, j] + diff[j] * xa for j in range(4)]
    e1 = [diff[j] * xs for j in range(4)]
    # along y: g = e(dy=0) + (e(dy=1) - e(dy=0)) (η_a + η' u), a quadratic for dz = 0, 1
    d0 = [e0[2 + z] - e0[z] for z in (0, 1)]
    d1 = [e1[2 + z] - e1[z] for z in (0, 1)]
    g0 = [e0[z] + d0[z] * ya for z in (0, 1)]
    g1 = [e1[z] + d0[z] * ys + d1[z] * ya for z in (0, 1)]
    g2 = [d1[z] * ys for z in (0, 1)]
    # along z: σ = g(dz=0) + (g(dz=1) - g(dz=0)) (ζ_a + ζ' u), the cubic
    h0, h1, h2 = g0[1] - g0[0], g1[1] - g1[0], g2[1] - g2[0]
    return [g0[0] + h0 * za, g1[0] + h0 * zs + h1 * za, g2[0] + h1 * zs + h2 * za, h2 * zs]


def _corner_cubic_grad_columns(grad, xa, xs, ya, ys, za, zs) -> list:
    """:class:`_CornerCubic`'s backward on arrays: the 8 corner values' gradient columns."""
    c0, c1, c2, c3 = (grad[:, p] for p in range(4))
    # the cubic's terms → h (the dz-differences) → g (the two quadratics)
    h0, h1, h2 = c1 * zs + c0 * za, c2 * zs + c1 * za, c3 * zs + c2 * za
    g0, g1, g2 = (c0 - h0, h0), (c1 - h1, h1), (c2 - h2, h2)
    # g → the dy-differences d and the edges e
    d0 = [g0[z] * ya + g1[z] * ys for z in (0, 1)]
    d1 = [g1[z] * ya + g2[z] * ys for z in (0, 1)]
    e0 = [g0[0] - d0[0], g0[1] - d0[1], d0[0], d0[1]]
    e1 = [g1[0] - d1[0], g1[1] - d1[1], d1[0], d1[1]]
    # e → the dx-differences → the corners: (dx = 0 edges, then dx = 1)
    diff = [e0[j] * xa + e1[j] * xs for j in range(4)]
    return [e0[j] - diff[j] for j in range(4)] + diff


def _segments(
    vertex_sigma: Tensor, aabb: Tensor, rays: Rays, sparse: bool = True, compact: bool = False
) -> _Structure:
    """The crossing segments a ray's Λ is summed over: ``start``, ``end`` ``[n, m]`` (each
    non-decreasing) and Λ at the segment starts' cumulative ``cum`` ``[n, m + 1]``
    (``cum[:, 0] = 0``, ``cum[:, j + 1] = cum[:, j] + ∫_{start_j}^{end_j} σ``), and, sparse
    only, each segment's cubic σ ``coef`` (:class:`SegmentCubics`, from
    :func:`segment_cubics`; None dense).

    Dense (``sparse=False``, the reference): every segment between consecutive grid-plane
    crossings, ``m = Rx + Ry + Rz``, integrated by 2-point Gauss–Legendre. Sparse: among the
    segments between consecutive crossings in the ray's stretch through occupied blocks
    (:func:`_box_candidates`: the same segments as the full sorted list has there), only those
    of non-zero length whose voxel has a non-zero corner (:func:`nonzero_voxels`; a segment
    lies in one voxel, its midpoint decides), packed to the front of each row after a
    zero-length segment at the origin (so Λ on the empty stretch before the first one reads 0
    and the inverse keeps the smallest ``t``), and padded with zero-length segments at the
    ray's last crossing; ``m`` is 1 + the largest count over the rays. Each kept segment
    carries its cubic (8 corner values read once), which its integral, Λ inside it, σ and the
    inverse all use. Between two packed segments σ ≡ 0, so Λ stays at ``cum`` there; the two
    give the same Λ to rounding (the same non-zero terms, each integrated exactly, summed in
    the same order).

    ``compact`` (sparse only): rows only for the rays with a kept segment, ``rows`` their
    indices (None where every ray has one, or not compact); the other rays' rows would hold
    the origin's segment, padding at their last crossing, cum 0 and the zero cubic.
    """
    if not sparse:
        s = voxel_crossings(rays, aabb, vertex_sigma.shape)
        a, b = s[:, :-1].contiguous(), s[:, 1:].contiguous()
        o, d = rays.origins[:, None, :], rays.directions[:, None, :]
        mid = o + (0.5 * (a + b))[..., None] * d
        skip = (b <= a) | ~inside_unit_box((mid - aabb[0]) / (aabb[1] - aabb[0]))
        seg = gl2_integral(vertex_sigma, aabb, o, d, a, b, skip)
        cum = torch.cat([seg.new_zeros(seg.shape[0], 1), torch.cumsum(seg, dim=1)], dim=1)
        return _Structure(a, b, cum, None, None, s[:, -1])
    # the candidate segments (flat, by ray, then along it), the kept ones among them in the
    # same order as in the dense list, and each one's place in its packed row
    occupied = nonzero_voxels(vertex_sigma)
    t, t_ray, count, last = _box_candidates(rays, aabb, occupied)
    n = rays.origins.shape[0]
    a, b, ray, same_ray = t[:-1], t[1:], t_ray[:-1], t_ray[:-1] == t_ray[1:]
    keep, index = _kept_segments(occupied, aabb, rays, ray, a, b, _drop_last(count, t_ray))
    keep &= same_ray
    kept = _nonzero_1d(keep)
    rows, a_k, b_k = (x.index_select(0, kept) for x in (ray, a, b))
    count = torch.bincount(rows, minlength=n)
    m = int(count.max()) + 1 if n else 1
    last_all, live, place_row, n_rows = last, None, rows, n
    has = count > 0
    if compact and not bool(has.all()):
        # rows only for the rays with a kept segment: a kept segment's row is its ray's rank
        # among them (the packing below is the same within each row)
        live = has.nonzero()[:, 0]
        place_row = (torch.cumsum(has, dim=0) - 1).index_select(0, rows)
        count, last, n_rows = count.index_select(0, live), last.index_select(0, live), len(live)
    first = torch.cumsum(count, dim=0) - count  # the first kept segment of each row
    pos = torch.arange(kept.shape[0], device=kept.device) - first.index_select(0, place_row) + 1
    last = last[:, None].expand(n_rows, m)
    start, end = last.clone(), last.clone()
    start[:, 0], end[:, 0] = 0.0, 0.0
    at = place_row * m + pos  # flat place in [n_rows, m]
    start.view(-1).index_copy_(0, at, a_k)
    end.view(-1).index_copy_(0, at, b_k)
    index_k = [i.index_select(0, kept) for i in index]
    coef_k = segment_cubics(vertex_sigma, aabb, rays, rows, index_k, a_k, b_k)
    # ∫ σ over the segment = (b - a) ∫_0^1 Σ c_p u^p du, by the very expression Λ inside a
    # segment uses (at u = 1), so that Λ at a segment's end equals the next cumulative sum
    # bit for bit (the inverse finds the flat stretch after it by comparing the two)
    seg_k = (b_k - a_k) * _cubic_antiderivative(coef_k.unbind(-1), torch.ones_like(a_k))
    seg = seg_k.new_zeros(n_rows * m).index_copy(0, at, seg_k).view(n_rows, m)
    cum = torch.cat([seg.new_zeros(n_rows, 1), torch.cumsum(seg, dim=1)], dim=1)
    # the cubics stay flat, one row per kept segment and a zero row last (the origin's and
    # the padding's), addressed through each place's row number: no [n, m, 4] copy
    coef = torch.cat([coef_k, coef_k.new_zeros(1, 4)])
    rows_k = torch.arange(kept.shape[0], device=at.device)
    slot = at.new_full((n_rows * m,), kept.shape[0]).index_copy_(0, at, rows_k)
    return _Structure(start, end, cum, SegmentCubics(coef, slot.view(n_rows, m)), live, last_all)


def _segment_of(start: Tensor, end: Tensor, t: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Index ``k`` of the last segment starting at or before ``t``, and its start and end."""
    k = torch.searchsorted(start, t.detach().contiguous(), right=True) - 1
    k = k.clamp(0, start.shape[1] - 1)
    return k, torch.gather(start, 1, k), torch.gather(end, 1, k)


def _located(start: Tensor, end: Tensor, t: Tensor, j: Tensor, a_j: Tensor, e_j: Tensor):
    """:func:`_segment_of` for ``t`` near segments ``j`` (``a_j``, ``e_j`` their ends): ``j``
    itself where start_j ≤ t < start_(j+1) (the rows are non-decreasing, so the search would
    find it), the search on the other elements (t on the next segment's start, or clamped to
    near or far)."""
    m = start.shape[1]
    after = torch.gather(start, 1, (j + 1).clamp_max(m - 1))
    stays = (a_j <= t) & ((j == m - 1) | (after > t))
    if bool(stays.all()):
        return j, a_j, e_j
    rows, cols = (~stays).nonzero(as_tuple=True)
    t_off = t[rows, cols][:, None].contiguous()
    k_off = torch.searchsorted(start.index_select(0, rows), t_off, right=True)[:, 0] - 1
    k_off = k_off.clamp(0, m - 1)
    off = (rows, cols)
    return (
        j.index_put(off, k_off),
        a_j.index_put(off, start[rows, k_off]),
        e_j.index_put(off, end[rows, k_off]),
    )


class SegmentCubics(NamedTuple):
    """The kept segments' cubics σ(u) = Σ_p c_p u^p: ``coef`` ``[K + 1, 4]``, one row per kept
    segment and a zero row last, and ``slot`` ``[n, m]``, the row of each place of the packed
    ``[n, m]`` structure (the zero row for the origin's segment and the padding)."""

    coef: Tensor
    slot: Tensor

    def at(self, k: Tensor) -> tuple[Tensor, ...]:
        """The cubics of segments ``k`` ``[n, q]`` (places in each ray's row) → (c0, c1, c2,
        c3), each ``[n, q]``."""
        return take_rows(self.coef, torch.gather(self.slot, 1, k)).unbind(-1)

    def detach(self) -> SegmentCubics:
        return SegmentCubics(self.coef.detach(), self.slot)

    def dense(self) -> Tensor:
        """``[n, m, 4]``: each place's cubic (zeros where no segment is kept)."""
        return gather_rows(self.coef, self.slot)


def _lam_in_segment(cum: Tensor, k: Tensor, a_k: Tensor, e_k: Tensor, c, t: Tensor) -> Tensor:
    """Λ(t) in segment ``k`` = ``[a_k, e_k]`` with cubic ``c`` (t ≥ a_k): cum_k + L ∫_0^u σ =
    cum_k + L (c0 u + c1 u²/2 + c2 u³/3 + c3 u⁴/4), u = (min(t, e_k) - a_k) / L (σ ≡ 0 past the
    segment's end up to the next one)."""
    length = e_k - a_k
    u = _fraction(torch.minimum(e_k, t) - a_k, length)
    return torch.gather(cum, 1, k) + length * _cubic_antiderivative(c, u)


def _sigma_in_segment(a_k: Tensor, e_k: Tensor, c, t: Tensor) -> Tensor:
    """σ(t) from segment ``[a_k, e_k]``'s cubic ``c``, 0 outside it (or where it is empty)."""
    length = e_k - a_k
    u = _fraction(t - a_k, length)
    c0, c1, c2, c3 = c
    sigma = c0 + u * (c1 + u * (c2 + u * c3))
    return torch.where((t >= a_k) & (t <= e_k) & (length > 0), sigma, torch.zeros_like(sigma))


def _density(start: Tensor, end: Tensor, coef: SegmentCubics, t: Tensor) -> Tensor:
    """σ(t) (no gradient) from the cubics of the structure ``start``, ``end``, ``coef``."""
    k, a_k, e_k = _segment_of(start.detach(), end.detach(), t)
    return _sigma_in_segment(a_k, e_k, coef.detach().at(k), t)


def _lam_and_density(
    start: Tensor, end: Tensor, cum: Tensor, coef: SegmentCubics, t: Tensor, found=None
):
    """``(Λ(t), σ(t))`` from one segment lookup and one read of the cubics (σ detached).
    ``found``: ``(j, start_j, end_j)``, where the inverse that gave ``t`` ended its search
    (:func:`_located` checks it and searches only where ``t`` left that segment)."""
    clamped = t.clamp_min(0.0)
    if found is None:
        k, a_k, e_k = _segment_of(start, end, clamped)
    else:
        k, a_k, e_k = _located(start, end, clamped, *found)
    c = coef.at(k)
    lam = _lam_in_segment(cum, k, a_k, e_k, c, clamped)
    with torch.no_grad():
        # at t < 0 the segment differs from density's, but both give σ = 0 there
        c = tuple(ci.detach() for ci in c)
        return lam, _sigma_in_segment(a_k, e_k, c, t.detach())


class _Structure(NamedTuple):
    """What :func:`_segments` builds: ``start``, ``end`` ``[r, m]``, ``cum`` ``[r, m + 1]``,
    ``coef`` (None dense), the rays the ``r`` rows belong to (``rows``; None: every ray, in
    order) and every ray's last crossing ``last`` ``[n]``."""

    start: Tensor
    end: Tensor
    cum: Tensor
    coef: SegmentCubics | None
    rows: Tensor | None
    last: Tensor


class _LiveRows(NamedTuple):
    """:meth:`GridOpticalDepth.live`: the rays with a kept segment, ``idx`` ``[n_live]``, and
    their rows of the structure (``idx`` None: a row for every ray, in order)."""

    idx: Tensor | None
    start: Tensor
    end: Tensor
    cum: Tensor
    coef: SegmentCubics

    @property
    def structure(self) -> tuple[Tensor, Tensor, Tensor, SegmentCubics]:
        return self.start, self.end, self.cum, self.coef

    def rows(self, t: Tensor) -> Tensor:
        """The structure's rows of ``t`` ``[n_rays, q]`` (``t`` itself where ``idx`` is None:
        a row for every ray)."""
        return t if self.idx is None else t.index_select(0, self.idx)

    def fill(self, values: Tensor, shape) -> Tensor:
        """``[n_rays, q]``: ``values`` (the structure's rows) in place, 0 elsewhere."""
        if self.idx is None:
            return values
        return values.new_zeros(shape).index_copy(0, self.idx, values)


def _fraction(offset: Tensor, length: Tensor) -> Tensor:
    """``offset / length``, 0 on zero-length segments (where ``offset`` is 0 too)."""
    return offset / torch.where(length > 0, length, torch.ones_like(length))


def _cubic_antiderivative(c, u: Tensor) -> Tensor:
    """∫_0^u Σ_p c_p v^p dv by Horner, ``c`` = (c0, c1, c2, c3)."""
    c0, c1, c2, c3 = c
    return u * (c0 + u * (c1 / 2 + u * (c2 / 3 + u * (c3 / 4))))


class GridOpticalDepth(RayOpticalDepth):
    """Exact Λ along fixed rays, the per-ray segment structure built once for many queries.

    An opacity-inversion render asks for Λ at the ray ends, inverts it and asks again at the
    samples; building the segments and their cumulative Λ once (with the gradient) serves all.

    Args:
        vertex_sigma: ``[Rx, Ry, Rz]`` non-negative vertex densities over ``aabb`` (the
            gradient flows into it).
        aabb: ``[2, 3]``.
        rays: ``n_rays`` rays (unit directions, so ``t`` is a distance).
        sparse: keep only the segments in voxels with a non-zero corner (the default: empty
            space costs a midpoint test and nothing else); False integrates every crossing
            segment (the dense reference). The two agree to rounding. Sparse treats a voxel
            whose corners are all 0 as structure, not as a value: the derivative with respect
            to those vertex values is 0 there (one-sided at 0; with a ReLU or a mask in front
            the parameters' gradient is 0 there either way).
    """

    def __init__(
        self,
        vertex_sigma: Tensor,
        aabb: Tensor,
        rays: Rays,
        *,
        sparse: bool = True,
        skip_empty_rays: bool = True,
    ):
        _check_vertex_sigma(vertex_sigma)
        super().__init__(rays)
        self.vertex_sigma, self.aabb = vertex_sigma, aabb.to(vertex_sigma)
        self._built = _segments(vertex_sigma, self.aabb, rays, sparse, compact=skip_empty_rays)
        self._whole: tuple | None = None

    def live(self) -> _LiveRows | None:
        """The rays with a kept segment and their rows of the structure (:class:`_LiveRows`),
        or None when every ray has a row (every ray has a kept segment, ``skip_empty_rays``
        is False, or the dense reference).

        A ray without one crosses only voxels whose 8 vertex values are 0: its Λ and σ are 0
        everywhere and, in this structure, independent of the vertex values (gradient 0), so
        it gets no row, and the queries fill its values in instead of computing them. On a
        trained scene that is most rays that miss the object (about half of a lego_truck
        batch)."""
        return None if self._built.rows is None else self._rows()

    def _rows(self) -> _LiveRows:
        """The built rows, whether for every ray (``idx`` None) or for the live ones only:
        the queries compute on these and fill the rest in."""
        b = self._built
        return _LiveRows(b.rows, b.start, b.end, b.cum, b.coef)

    def _structure(self) -> tuple:
        """``(start, end, cum, coef)`` with a row for every ray: the built one, or the live
        rows spread out (the others: the origin's segment, padding at the last crossing, cum
        0, the zero cubic, what the build gives a ray without a kept segment)."""
        b = self._built
        if b.rows is None:
            return b.start, b.end, b.cum, b.coef
        if self._whole is None:
            with torch.enable_grad():  # with the build's graph, whichever mode asks first
                self._whole = self._spread(b)
        return self._whole

    @staticmethod
    def _spread(b: _Structure) -> tuple:
        """The live rows of ``b`` spread into a row for every ray."""
        n, m = b.last.shape[0], b.start.shape[1]
        start = b.last[:, None].expand(n, m).clone()
        start[:, 0] = 0.0
        zero_row = b.coef.coef.shape[0] - 1
        return (
            start.index_copy(0, b.rows, b.start),
            start.index_copy(0, b.rows, b.end),
            b.cum.new_zeros(n, m + 1).index_copy(0, b.rows, b.cum),
            SegmentCubics(
                b.coef.coef,
                b.coef.slot.new_full((n, m), zero_row).index_copy(0, b.rows, b.coef.slot),
            ),
        )

    @property
    def start(self) -> Tensor:
        """``[n_rays, m]`` segment starts (see :func:`_segments`)."""
        return self._structure()[0]

    @property
    def end(self) -> Tensor:
        """``[n_rays, m]`` segment ends."""
        return self._structure()[1]

    @property
    def cum(self) -> Tensor:
        """``[n_rays, m + 1]`` Λ at the segment starts."""
        return self._structure()[2]

    @property
    def coef(self) -> SegmentCubics | None:
        """The segments' cubics (None for the dense reference)."""
        return self._structure()[3]

    @property
    def segments(self) -> int:
        """Segments per ray in the structure (the padded width ``m``)."""
        return self._built.start.shape[1]

    def __call__(self, t: Tensor) -> Tensor:
        """Λ(t) = ∫_0^t σ from each ray's origin, ``t`` ``[n_rays, n]`` ≥ 0 (negatives clamped
        to 0) → ``[n_rays, n]``, non-decreasing in ``t``."""
        _check_rays_t(self.rays, t)
        t = t.clamp_min(0.0)
        r = self._rows()
        return r.fill(self._at(self.vertex_sigma, *r.structure, r.rows(t)), t.shape)

    def _at(self, vertex_sigma, start, end, cum, coef, t):
        # The last segment starting at or before t (segment 0 starts at the origin); past its
        # end σ ≡ 0 up to the next one, so the partial integral stops at the end.
        k, a_k, e_k = _segment_of(start, end, t)
        if coef is None:  # dense reference: Gauss–Legendre on [a_k, min(t, end_k)]
            o, d = self.rays.origins[:, None, :], self.rays.directions[:, None, :]
            b_k = torch.minimum(e_k, t)
            return torch.gather(cum, 1, k) + gl2_integral(vertex_sigma, self.aabb, o, d, a_k, b_k)
        return _lam_in_segment(cum, k, a_k, e_k, coef.at(k), t)

    @torch.no_grad()
    def density(self, t: Tensor) -> Tensor | None:
        """σ(t) ``[n_rays, n]`` from the kept segments' cubics (0 between them); None for the
        dense reference (its σ comes from the field)."""
        _check_rays_t(self.rays, t)
        if self._built.coef is None:
            return None
        t = t.detach()
        r = self._rows()
        return r.fill(_density(r.start, r.end, r.coef, r.rows(t)), t.shape)

    def with_density(self, t: Tensor) -> tuple[Tensor, Tensor | None]:
        """``(Λ(t), σ(t))`` as :meth:`__call__` and :meth:`density` give them, from one segment
        lookup and one read of the cubics (σ without gradient)."""
        _check_rays_t(self.rays, t)
        if self._built.coef is None:
            return self(t), None
        r = self._rows()
        lam, sigma = _lam_and_density(*r.structure, r.rows(t))
        return r.fill(lam, t.shape), r.fill(sigma, t.shape)

    @torch.no_grad()
    def invert(self, tau: Tensor, near: Tensor, far: Tensor) -> Tensor:
        """The ``t`` in ``[near, far]`` with Λ(t) - Λ(near) = τ (the integrators' convention).

        Args:
            tau: ``[n_rays, m]`` target optical depths measured from ``near``.
            near, far: ``[n_rays]``; the result is clamped to ``[near, far]`` (τ beyond
                Λ(far) - Λ(near) gives ``far``).

        Returns:
            ``[n_rays, m]`` (no gradient: integrators attach implicit-function gradients).
            Where σ is 0 on a stretch Λ is flat and the smallest such ``t`` is returned.
        """
        _check_rays_t(self.rays, tau, "tau")
        return self._invert_rows(tau, near, far, None)[0]

    def invert_with_density(
        self, tau: Tensor, near: Tensor, far: Tensor, lam_near: Tensor | None = None
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """``t = invert(tau, near, far)`` and ``with_density(t)``, the same values to the bit:
        Λ and σ at ``t`` are read from the segments the inverse ended in (searched again only
        where ``t`` left them), and ``lam_near`` (Λ(near) ``[n_rays]`` as :meth:`__call__`
        gives it), when passed, is not computed again."""
        _check_rays_t(self.rays, tau, "tau")
        if self._built.coef is None:
            return super().invert_with_density(tau, near, far, lam_near)
        t, found = self._invert_rows(tau, near, far, lam_near)
        r = self._rows()
        lam, sigma = _lam_and_density(*r.structure, r.rows(t), found)
        return t, r.fill(lam, t.shape), r.fill(sigma, t.shape)

    @torch.no_grad()
    def _invert_rows(self, tau, near, far, lam_near):
        """:meth:`invert`, and where each live row's search ended (see :meth:`_invert`)."""
        live = self.live()
        if live is None:
            return self._invert(*self._rows().structure, tau, near, far, lam_near)
        # a ray without density: what the search below gives it (segment 0, [0, 0], t = 0,
        # or far where τ > Λ = 0), clamped to [near, far] alike
        t = torch.where(tau > 0, far[:, None].expand_as(tau), torch.zeros_like(tau))
        t = torch.minimum(torch.maximum(t, near[:, None]), far[:, None])
        i = live.idx
        rows = [x.index_select(0, i) for x in (tau, near, far)]
        inv, found = self._invert(
            *live.structure, *rows, None if lam_near is None else lam_near.index_select(0, i)
        )
        return t.index_copy_(0, i, inv), found

    def _invert(self, start, end, cum, coef, tau, near, far, lam_near=None):
        """:meth:`invert` on the rays of ``start``, ``end``, ``cum``, ``coef`` (all of them, or
        the live ones with their ``tau``, ``near``, ``far``, ``lam_near``) → ``t`` and, for
        the sparse structure, ``(j, start_j, end_j)``, the segment each search ended in (None
        dense)."""
        vertex_sigma, aabb, rays = self.vertex_sigma.detach(), self.aabb, self.rays
        start, end, cum = start.detach(), end.detach(), cum.detach()
        coef = None if coef is None else coef.detach()
        if lam_near is None:
            near_t = near.to(start.dtype)[:, None].clamp_min(0.0)
            lam_near = self._at(vertex_sigma, start, end, cum, coef, near_t)
        else:
            lam_near = lam_near.detach()[:, None]
        tau = tau + lam_near  # from the origin on
        # Segment j covers [start_j, end_j]; take the first with cum[j + 1] >= tau (the packed
        # segments are known to lie in the box: nothing is re-tested here).
        j = torch.searchsorted(cum[:, 1:].contiguous(), tau.contiguous(), right=False)
        j = j.clamp(0, start.shape[1] - 1)
        a, b = torch.gather(start, 1, j), torch.gather(end, 1, j)
        base = torch.gather(cum, 1, j)
        length = b - a
        dtype, device = start.dtype, start.device
        if coef is not None:  # sparse: the segment's cubic σ(a + u L), u in [0, 1]
            c = coef.at(j)
        else:  # dense reference: the cubic from 4 interior samples (Lagrange → monomials)
            nodes = torch.tensor(CUBIC_NODES, dtype=dtype, device=device)
            vander = nodes[:, None] ** torch.arange(4, dtype=dtype, device=device)
            o, d = rays.origins[:, None, None, :], rays.directions[:, None, None, :]
            x = o + (a[..., None] + nodes * length[..., None])[..., None] * d
            sol = torch.linalg.solve(vander, grid_sigma(vertex_sigma, aabb, x)[..., None])
            c = sol[..., 0].unbind(-1)
        # Λ(a + u L) = base + L P(u) with P(u) = ∫_0^u σ(a + v L) dv = Σ_k c_k u^(k+1)/(k+1)
        # and P'(u) = σ(a + u L); both by Horner.
        target = tau - base
        tol = torch.clamp(
            INVERT_TOL * target.abs().clamp_min(1.0),
            min=INVERT_ULPS * torch.finfo(dtype).eps * tau.abs().clamp_min(1.0),
        )
        u = _safeguarded_newton(tuple(ci * length for ci in c), target, tol)
        t = a + u * length
        # τ above the total along the ray: no solution, the ray ends at far.
        t = torch.where(tau > cum[:, -1:], far[:, None].expand_as(t), t)
        t = torch.minimum(torch.maximum(t, near[:, None]), far[:, None])
        return t, None if coef is None else (j, a, b)


def _safeguarded_newton(s, target, tol):
    """Solve ``P(u) = u (p1 + u (p2 + u (p3 + u p4))) = target`` for ``u`` in [0, 1], where
    ``P' = s0 + u (s1 + u (s2 + u s3)) ≥ 0`` (``s`` = (s0, s1, s2, s3), so p_k = s_(k-1) / k):
    Newton from the linear guess target / P(1), bisection where a step leaves the bracket or the
    slope is 0, until ``|P(u) - target| ≤ tol`` or :data:`INVERT_MAX_ITERS` steps.
    Element-wise; the ones that have converged are dropped from the iteration (most do within
    2 steps), which changes no value: each element sees the same arithmetic it would see in a
    full-width loop.

    On the CPU the loop runs on numpy views of the same arrays. Each step is the same IEEE
    operation on the same values (multiply, add, divide, compare, select), so the result is the
    same to the bit (tested against the loop on tensors), and one numpy call costs a fraction
    of a torch dispatch: the loop is ~40 small operations per step, and the few hundred
    elements that need 20-odd bisection-bound steps were all dispatch (35,536 samples of a
    lego_truck batch: 7.2 -> 4.2 ms)."""
    s0, s1, s2, s3 = s
    p = (s0, s1 / 2, s2 / 3, s3 / 4)
    total = p[0] + p[1] + p[2] + p[3]
    u = (target / total.clamp_min(torch.finfo(target.dtype).tiny)).clamp(0.0, 1.0)
    state = [x.detach().reshape(-1) for x in (u, *p, *s, target, tol)]
    return _newton_loop(state, on_numpy=_on_numpy(u)).view(u.shape)


def _newton_loop(state: list[Tensor], on_numpy: bool) -> Tensor:
    """:func:`_safeguarded_newton`'s iteration on flat tensors ``state`` = (u, p1, p2, p3, p4,
    s0, s1, s2, s3, target, tol) → u, on numpy views of them when ``on_numpy`` (CPU)."""
    u, p1, p2, p3, p4, s0, s1, s2, s3, target, tol = state
    out = u.clone()
    live = torch.arange(out.shape[0], device=out.device)
    lo, hi = torch.zeros_like(u), torch.ones_like(u)
    xp, into = torch, out
    if on_numpy:
        xp, into = np, out.numpy()  # a view: writes land in ``out``
        live, u, lo, hi, p1, p2, p3, p4, s0, s1, s2, s3, target, tol = (
            x.contiguous().numpy()
            for x in (live, u, lo, hi, p1, p2, p3, p4, s0, s1, s2, s3, target, tol)
        )
    for _ in range(INVERT_MAX_ITERS):
        f = u * (p1 + u * (p2 + u * (p3 + u * p4))) - target
        done = abs(f) <= tol
        if bool(done.all()):
            break
        lo = xp.where(f < 0, u, lo)
        hi = xp.where(f > 0, u, hi)
        g = s0 + u * (s1 + u * (s2 + u * s3))
        newton = u - f / xp.where(g > 0, g, xp.ones_like(g))
        ok = (g > 0) & (newton > lo) & (newton < hi)
        step = xp.where(ok, newton, 0.5 * (lo + hi))
        # the converged ones written out, the others kept (one index list, then gathers)
        fin, go = _where_true(done), _where_true(~done)
        _put(into, _take(live, fin), _take(u, fin))
        live, u, lo, hi, p1, p2, p3, p4, s0, s1, s2, s3, target, tol = (
            _take(x, go) for x in (live, step, lo, hi, p1, p2, p3, p4, s0, s1, s2, s3, target, tol)
        )
    _put(into, live, u)
    return out


def _nonzero_1d(mask: Tensor) -> Tensor:
    """The indices ``[k]`` (int64, ascending) of the True entries of a flat bool tensor: by
    numpy on the CPU, where ``torch.nonzero`` is slow (212,000 candidates of a training
    batch: 0.17 against 1.7 ms), else ``nonzero``."""
    if _on_numpy(mask):
        return torch.from_numpy(_where_true(mask.numpy()))
    return _where_true(mask)


def _where_true(mask):
    """The indices of the True entries of a flat tensor or numpy array."""
    return mask.nonzero()[0] if isinstance(mask, np.ndarray) else mask.nonzero()[:, 0]


def _put(into, index, values) -> None:
    """``into[index] = values`` (a flat tensor by ``index_copy_``, or a numpy array)."""
    if isinstance(into, np.ndarray):
        into[index] = values
    else:
        into.index_copy_(0, index, values)


def _take(x, index):
    """``x[index]`` for a flat tensor (by ``index_select``, the fast gather) or numpy array."""
    return x[index] if isinstance(x, np.ndarray) else x.index_select(0, index)


class ExactGridOpticalDepth:
    """The :class:`~methods.fields.base.ExactOpticalDepth` capability for a grid field whose σ
    is the trilinear interpolation of its non-negative ``vertex_sigma()`` over ``aabb`` (0
    outside). Mixed into ours_grid, Plenoxels and DVGO (activate-then-interpolate), so all
    three integrate, skip and invert the same way: a voxel is skipped when its 8 vertex values
    are 0 (pruned, masked or clamped), read from ``vertex_sigma()`` itself."""

    def optical_depth_along(self, rays: Rays) -> GridOpticalDepth:
        """Exact Λ along ``rays``, segments built once for several queries and inversions;
        voxels whose vertex values are all 0 are not integrated."""
        return GridOpticalDepth(self.vertex_sigma(), self.aabb, rays)

    def optical_depth(self, rays: Rays, t: Tensor) -> Tensor:
        """Exact Λ(t) = ∫_0^t σ ``[n_rays, n]`` from each ray's origin."""
        return self.optical_depth_along(rays)(t)

    def invert_optical_depth(self, rays: Rays, tau: Tensor, near: Tensor, far: Tensor) -> Tensor:
        """``t`` ``[n_rays, m]`` in [near, far] with Λ(t) - Λ(near) = τ (no gradient)."""
        with torch.no_grad():
            return self.optical_depth_along(rays).invert(tau, near, far)


def grid_optical_depth(vertex_sigma: Tensor, aabb: Tensor, rays: Rays, t: Tensor) -> Tensor:
    """Exact Λ(t) = ∫_0^t σ from each ray's origin (one query; see :class:`GridOpticalDepth`).

    Args:
        vertex_sigma: ``[Rx, Ry, Rz]`` non-negative vertex densities over ``aabb`` (the
            gradient flows into it).
        aabb: ``[2, 3]``.
        rays: ``n_rays`` rays (unit directions, so ``t`` is a distance).
        t: ``[n_rays, n]`` query parameters, ≥ 0 (negative values are clamped to 0).

    Returns:
        ``[n_rays, n]``, non-decreasing in ``t``.
    """
    return GridOpticalDepth(vertex_sigma, aabb, rays)(t)


@torch.no_grad()
def invert_grid_optical_depth(
    vertex_sigma: Tensor, aabb: Tensor, rays: Rays, tau: Tensor, near: Tensor, far: Tensor
) -> Tensor:
    """The ``t`` in ``[near, far]`` with Λ(t) - Λ(near) = τ (see :meth:`GridOpticalDepth.invert`;
    Λ as :func:`grid_optical_depth`, from the origin)."""
    return GridOpticalDepth(vertex_sigma, aabb, rays).invert(tau, near, far)


def simpson_optical_depth(
    vertex_sigma: Tensor, aabb: Tensor, rays: Rays, t: Tensor, n_points: int = 20001
) -> Tensor:
    """Reference for tests: composite Simpson on ``n_points`` (odd) points per query over the
    part of [0, t] inside the box (σ jumps at the box faces, which Simpson would smear), found
    by a per-ray slab test independent of :func:`voxel_crossings`."""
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


__all__ = [
    "BLOCK",
    "CUBIC_NODES",
    "ExactGridOpticalDepth",
    "GridOpticalDepth",
    "INVERT_MAX_ITERS",
    "INVERT_TOL",
    "SegmentCubics",
    "block_mask",
    "grid_optical_depth",
    "invert_grid_optical_depth",
    "nonzero_voxels",
    "segment_cubics",
    "simpson_optical_depth",
]
