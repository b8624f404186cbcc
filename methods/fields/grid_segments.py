"""The grid optical depth's structure: which crossing segments each ray keeps, packed per ray.

What: the segments between consecutive grid-plane crossings of a ray, of which only those of
non-zero length in a voxel with a non-zero corner are kept (:func:`build_segments`), with
their cubics (:mod:`methods.fields.grid_cubics`) and the cumulative Λ at their starts. A first
pass over the planes of blocks of :data:`BLOCK`³ voxels finds each ray's stretch through
occupied blocks; only the crossings in it are sorted (flat, one sort over all rays) and
tested. Why: empty space then costs one midpoint test per segment and nothing else. Invariant:
the kept segments are exactly those the full sorted list of a ray's crossings keeps, with the
same ends in the same order (tested against that list).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from nvsbench.methods.encodings.vertex_mask import voxel_mask_from_vertices
from nvsbench.methods.fields.grid_cubics import (
    SegmentCubics,
    cubic_antiderivative,
    segment_cubics,
)
from nvsbench.methods.numerics.numpy_route import (
    cell_lookup,
    nonempty_where,
    nonzero_1d,
    select_sorted,
    voxel_indices,
)
from nvsbench.methods.numerics.voxel_crossing import axis_crossings, unit_rays
from nvsbench.methods.rays import Rays

# Crossings within this margin (relative to 1 + the box exit's t) of a ray's stretch inside the
# box are candidates for kept segments too, so that rounding at a box face never drops one.
BOX_MARGIN = 1e-4

# Blocks of BLOCK³ voxels: a first pass over the block planes (every BLOCK-th grid plane) finds
# each ray's stretch through blocks with an occupied voxel, and only the grid-plane crossings
# in it are sorted and tested (most rays cross few occupied blocks, many none).
BLOCK = 8


class Structure(NamedTuple):
    """What :func:`build_segments` builds: ``start``, ``end`` ``[r, m]``, ``cum`` ``[r, m + 1]``,
    the cubics ``coef``, the rays the ``r`` rows belong to (``rows``; None: every ray, in
    order) and every ray's last crossing ``last`` ``[n]``."""

    start: Tensor
    end: Tensor
    cum: Tensor
    coef: SegmentCubics
    rows: Tensor | None
    last: Tensor


def nonzero_voxels(vertex_sigma: Tensor) -> Tensor:
    """Bool ``[Rx-1, Ry-1, Rz-1]``: voxels with a non-zero corner. With non-negative vertex
    values a voxel whose 8 corners are 0 has σ ≡ 0 (trilinear weights times zeros), so it is
    exactly empty whatever mask or activation made it so."""
    return voxel_mask_from_vertices(vertex_sigma.detach() > 0)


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


def build_segments(vertex_sigma: Tensor, aabb: Tensor, rays: Rays, compact: bool) -> Structure:
    """The crossing segments a ray's Λ is summed over: ``start``, ``end`` ``[n, m]`` (each
    non-decreasing), Λ at the segment starts ``cum`` ``[n, m + 1]`` (``cum[:, 0] = 0``,
    ``cum[:, j + 1] = cum[:, j] + ∫_{start_j}^{end_j} σ``) and each segment's cubic ``coef``.

    Among the segments between consecutive crossings in the ray's stretch through occupied
    blocks (:func:`_box_candidates`: the same segments as the full sorted list has there),
    only those of non-zero length whose voxel has a non-zero corner (:func:`nonzero_voxels`;
    a segment lies in one voxel, its midpoint decides) are kept, packed to the front of each
    row after a zero-length segment at the origin (so Λ on the empty stretch before the first
    one reads 0 and the inverse keeps the smallest ``t``), and padded with zero-length
    segments at the ray's last crossing; ``m`` is 1 + the largest count over the rays.
    Between two packed segments σ ≡ 0, so Λ stays at ``cum`` there.

    ``compact``: rows only for the rays with a kept segment, ``rows`` their indices (None
    where every ray has one, or not compact); the other rays' rows would hold the origin's
    segment, padding at their last crossing, cum 0 and the zero cubic.
    """
    # the candidate segments (flat, by ray, then along it), the kept ones among them in the
    # same order as in the full sorted list, and each one's place in its packed row
    occupied = nonzero_voxels(vertex_sigma)
    t, t_ray, count, last = _box_candidates(rays, aabb, occupied)
    n = rays.origins.shape[0]
    a, b, ray, same_ray = t[:-1], t[1:], t_ray[:-1], t_ray[:-1] == t_ray[1:]
    res = tuple(v + 1 for v in occupied.shape)
    index, inside = voxel_indices(unit_rays(rays, aabb), res, ray, 0.5 * (a + b), count)
    kept = nonzero_1d(nonempty_where(a, b, inside, cell_lookup(occupied, index), same_ray))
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
    seg_k = (b_k - a_k) * cubic_antiderivative(coef_k.unbind(-1), torch.ones_like(a_k))
    seg = seg_k.new_zeros(n_rows * m).index_copy(0, at, seg_k).view(n_rows, m)
    cum = torch.cat([seg.new_zeros(n_rows, 1), torch.cumsum(seg, dim=1)], dim=1)
    # the cubics stay flat, one row per kept segment and a zero row last (the origin's and
    # the padding's), addressed through each place's row number: no [n, m, 4] copy
    coef = torch.cat([coef_k, coef_k.new_zeros(1, 4)])
    rows_k = torch.arange(kept.shape[0], device=at.device)
    slot = at.new_full((n_rows * m,), kept.shape[0]).index_copy_(0, at, rows_k)
    return Structure(start, end, cum, SegmentCubics(coef, slot.view(n_rows, m)), live, last_all)


def _box_candidates(
    rays: Rays, aabb: Tensor, occupied: Tensor
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The grid-plane crossings a kept segment can start or end at, flat: every crossing
    (:func:`~methods.numerics.voxel_crossing.axis_crossings`) in the ray's stretch through
    occupied blocks (:func:`_occupied_stretch`, widened by ``BOX_MARGIN`` against rounding at
    its ends), sorted by ray, then along it.

    Args:
        occupied: bool ``[Rx-1, Ry-1, Rz-1]``, the voxels a kept segment can lie in.

    Returns ``t`` ``[N]``, its ray ``[N]`` (non-decreasing), the candidates per ray ``[n]``
    less one on the last candidate's ray (the count of ``t[:-1]``, for
    :func:`~methods.numerics.numpy_route.voxel_indices`) and each ray's last crossing
    ``[n]``. Being all crossings in an interval, a ray's candidates are a contiguous run of
    its full sorted list, so consecutive candidates bound the same segments that list has
    there; the stretch holds every kept segment, and its ends may add segments outside the box
    or in empty voxels, which the midpoint test rejects as it would in the full list.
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
    t, t_ray, count = select_sorted(parts, lo - margin, hi + margin)
    return t, t_ray, _drop_last(count, t_ray), last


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
    cols = [sorted(set(range(0, r, BLOCK)) | {r - 1}) for r in res]
    coarse = [
        s.index_select(1, torch.tensor(c, device=s.device))
        for s, c in zip(parts, cols, strict=True)
    ]
    t, t_ray, count = select_sorted(coarse, lo, hi)
    a, b, ray = t[:-1], t[1:], t_ray[:-1]
    index, _ = voxel_indices(
        unit_rays(rays, aabb), res, ray, 0.5 * (a + b), _drop_last(count, t_ray)
    )
    in_marked = cell_lookup(block_mask(occupied, BLOCK), index, BLOCK)
    live = (b > a) & (ray == t_ray[1:]) & in_marked
    n = lo.shape[0]
    start = lo.new_full((n,), math.inf).scatter_reduce_(
        0, ray, torch.where(live, a, math.inf), "amin"
    )
    end = lo.new_full((n,), -math.inf).scatter_reduce_(
        0, ray, torch.where(live, b, -math.inf), "amax"
    )
    return start, end


def _drop_last(count: Tensor, ray: Tensor) -> Tensor:
    """``count`` ``[n]``, the entries per ray of the non-decreasing ``ray`` ``[N]``, for
    ``ray[:-1]`` (one fewer on the last entry's ray)."""
    if ray.shape[0] == 0:
        return count
    return count.index_add(0, ray[-1:], count.new_full((1,), -1))


__all__ = ["BLOCK", "BOX_MARGIN", "Structure", "block_mask", "build_segments", "nonzero_voxels"]
