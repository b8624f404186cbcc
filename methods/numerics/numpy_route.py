"""The CPU's numpy route for flat passes over rays' grid crossings: tensors in, tensors out.

What: the grid optical depth's passes over candidate crossings (select, sort, voxel lookup,
index lists) and its column arithmetic (:func:`columns`, :func:`column_list`), each run on
numpy views of the tensors' arrays where :func:`~methods.numerics.interpolation.on_numpy` (the
one switch) says so, on the tensors otherwise. Why: on the CPU numpy's comparisons,
selections, sorts and element-wise operations on these flat arrays cost a fraction of torch's
dispatch; columns that more arithmetic reads stay contiguous (numpy's loops over strided
views are not vectorised). Invariant:
every function takes and returns tensors whatever the route, and both routes do the same IEEE
operations on the same values, so they return the same bits (tests switch the route off).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor

from nvsbench.methods.numerics import interpolation


def on_numpy(x: Tensor) -> bool:
    """The switch, :func:`~methods.numerics.interpolation.on_numpy` (read at each call, so a
    test that switches it there switches every route here)."""
    return interpolation.on_numpy(x)


def columns(op: Callable, *tensors: Tensor) -> Tensor:
    """``op`` (operator arithmetic: arrays → a list of ``[k]`` columns) on ``tensors``, the
    columns stacked to ``[k, c]``: on numpy views where :func:`on_numpy`, else on the
    tensors."""
    if on_numpy(tensors[0]):
        cols = op(*(t.detach().numpy() for t in tensors))
        return torch.from_numpy(np.stack(cols, axis=1))
    return torch.stack(op(*tensors), dim=1)


def column_list(op: Callable, *tensors: Tensor) -> list[Tensor]:
    """``op`` on ``tensors`` as :func:`columns` runs it, the columns kept apart (each ``[k]``,
    contiguous): for columns that more column arithmetic reads. The views of a stacked ``[k,
    c]`` (``unbind(1)``) are strided, and numpy's and torch's element-wise loops over strided
    arrays run slower than over contiguous ones, in every operation that reads them."""
    if on_numpy(tensors[0]):
        return [torch.from_numpy(c) for c in op(*(t.detach().numpy() for t in tensors))]
    return list(op(*tensors))


def nonzero_1d(mask: Tensor) -> Tensor:
    """The indices ``[k]`` (int64, ascending) of the True entries of a flat bool tensor (numpy's
    ``nonzero`` where :func:`on_numpy`: torch's is slow on the CPU)."""
    if on_numpy(mask):
        return torch.from_numpy(mask.numpy().nonzero()[0])
    return mask.nonzero()[:, 0]


def sort_by_ray(t: Tensor, ray: Tensor) -> tuple[Tensor, Tensor]:
    """``t`` ``[N]`` (≥ 0) and its ``ray`` ``[N]`` sorted by ray, then by ``t``."""
    if t.dtype == torch.float32:
        # one sort of int64 keys (ray, bits of t): the bits of a non-negative float order as
        # the float does (t + 0.0 turns -0.0 into +0.0). Only the sorted keys are needed, and
        # any sort gives the same array. The keys come as one ray-major run per axis, each
        # ray's stretch of it monotone in t, which numpy's stable sort (timsort) merges.
        keys = (ray << 32) | (t + 0.0).view(torch.int32).to(torch.int64)
        if on_numpy(keys):
            keys = torch.from_numpy(np.sort(keys.numpy(), kind="stable"))
        else:
            keys = torch.sort(keys).values
        return (keys & 0xFFFFFFFF).to(torch.int32).view(torch.float32), keys >> 32
    order = torch.argsort(t, stable=True)
    order = order.index_select(0, torch.argsort(ray.index_select(0, order), stable=True))
    return t.index_select(0, order), ray.index_select(0, order)


def select_sorted(parts: list[Tensor], lo: Tensor, hi: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The entries of ``parts`` (``[n, R_axis]`` each) in ``[lo, hi]`` ``[n]``, flat and sorted
    by row, then by value: (values ``[N]``, row ``[N]``, entries per row ``[n]``). In float32
    on numpy where :func:`on_numpy` (the keys of :func:`sort_by_ray` built directly)."""
    if on_numpy(lo) and all(s.dtype == torch.float32 for s in (lo, hi, *parts)):
        return _select_sorted_numpy(parts, lo, hi)
    rows = torch.arange(lo.shape[0], device=lo.device)
    t, ray, count = [], [], 0
    for s in parts:  # each axis's candidates flat, row-major (by ray); the sort interleaves them
        cand = (s >= lo[:, None]) & (s <= hi[:, None])
        t.append(s.masked_select(cand))
        per_row = cand.sum(dim=1)
        ray.append(rows.repeat_interleave(per_row))
        count = count + per_row
    return *sort_by_ray(torch.cat(t), torch.cat(ray)), count


def _select_sorted_numpy(
    parts: list[Tensor], lo: Tensor, hi: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """:func:`select_sorted` for float32 in numpy: the same comparisons, the same selection in
    the same order and the same (ray, bits of t) keys as the torch route, so the same arrays."""
    lo_, hi_ = lo.detach().numpy()[:, None], hi.detach().numpy()[:, None]
    row_keys = np.arange(lo_.shape[0], dtype=np.int64) << 32
    keys, count = [], 0
    for s in parts:  # as in the torch route: each axis's candidates flat, by ray
        v = s.detach().numpy()
        cand = (v >= lo_) & (v <= hi_)
        bits = (v[cand] + np.float32(0.0)).view(np.int32).astype(np.int64)
        per_row = cand.sum(axis=1)
        keys.append(np.repeat(row_keys, per_row) | bits)
        count = count + per_row
    keys = np.sort(np.concatenate(keys), kind="stable")  # see sort_by_ray
    t = (keys & 0xFFFFFFFF).astype(np.int32).view(np.float32)
    return torch.from_numpy(t), torch.from_numpy(keys >> 32), torch.from_numpy(count)


def voxel_indices(
    unit: Tensor, res, ray: Tensor, t: Tensor, count: Tensor | None = None
) -> tuple[list[Tensor], Tensor]:
    """The voxel of points ``t`` ``[N]`` on rays ``ray`` ``[N]``: its index along each axis (3
    float ``[N]``, floored and clamped to the grid of ``res`` vertices, so u = 1 belongs to the
    last voxel), and whether the point lies in the box (bool ``[N]``).

    ``unit`` ``[n, 6]``: the rays in the box's unit coordinates
    (:func:`~methods.numerics.voxel_crossing.unit_rays`), so one multiply-add per axis, by
    torch's ``addcmul`` on both routes (fused, rounded once, which numpy has no operation
    for); the comparisons, floor and clamp after it run on numpy where :func:`on_numpy`.
    ``count`` ``[n]``: the points per ray when ``ray`` is non-decreasing (then the rays'
    values are repeated rather than gathered: the same columns, faster)."""
    cols = unit.t().contiguous()  # [6, n]
    numpy_route = on_numpy(t)
    if numpy_route and count is not None:
        reps = count.numpy()
        cols = [torch.from_numpy(np.repeat(c, reps)) for c in cols.numpy()]
    else:
        cols = [c.index_select(0, ray) for c in cols]
    if not numpy_route:
        inside, index = torch.ones_like(t, dtype=torch.bool), []
        for axis, r in enumerate(res):
            u = torch.addcmul(cols[axis], t, cols[3 + axis])
            inside &= (u >= 0.0) & (u <= 1.0)
            index.append((u * (r - 1)).floor_().clamp_(0, r - 2))
        return index, inside
    inside, index = np.ones(t.shape, dtype=bool), []
    for axis, r in enumerate(res):
        u = torch.addcmul(cols[axis], t, cols[3 + axis]).numpy()
        inside &= (u >= 0.0) & (u <= 1.0)
        i = np.floor(u * u.dtype.type(r - 1), out=u)
        index.append(torch.from_numpy(np.clip(i, 0, r - 2, out=i)))
    return index, torch.from_numpy(inside)


_NUMPY_INT = {torch.int32: np.int32, torch.int64: np.int64}


def flat_index(index: list[Tensor], shape, cell: int = 1, dtype=torch.int64) -> Tensor:
    """The row-major flat index ``[N]`` (``dtype``) into an array of ``shape`` of the cells of
    voxel indices ``index`` (3 ``[N]``, integer-valued, float or int), a cell being ``cell``³
    voxels: on numpy where :func:`on_numpy` (its casts and integer arithmetic on these columns
    cost a fraction of torch's)."""
    numpy_route = on_numpy(index[0])
    flat = 0
    for i, n in zip(index, shape, strict=True):
        i = i.numpy().astype(_NUMPY_INT[dtype]) if numpy_route else i.to(dtype)
        flat = flat * n + (i // cell if cell > 1 else i)
    return torch.from_numpy(flat) if numpy_route else flat


def cell_lookup(table: Tensor, index: list[Tensor], cell: int = 1) -> Tensor:
    """``table`` (bool ``[Nx, Ny, Nz]``) at the cells of voxel indices ``index`` (3 ``[N]``,
    integer-valued, float or int), a cell being ``cell``³ voxels → bool ``[N]``."""
    flat_table = table.reshape(-1)
    # the flat index in int32 below 2^31 cells (half the bytes to convert and combine)
    dtype = torch.int32 if flat_table.numel() < 2**31 else torch.int64
    flat = flat_index(index, table.shape, cell, dtype)
    if on_numpy(index[0]):
        return torch.from_numpy(flat_table.numpy()[flat.numpy()])
    return flat_table.index_select(0, flat)


def nonempty_where(a: Tensor, b: Tensor, *masks: Tensor) -> Tensor:
    """``(b > a) & masks[0] & masks[1] & ...`` (bool ``[N]``): the segments ``[a, b]`` of
    non-zero length where every mask holds (on numpy where :func:`on_numpy`)."""
    if on_numpy(a):
        out = b.detach().numpy() > a.detach().numpy()
        for m in masks:
            out &= m.numpy()
        return torch.from_numpy(out)
    out = b > a
    for m in masks:
        out = out & m
    return out


__all__ = [
    "cell_lookup",
    "column_list",
    "columns",
    "flat_index",
    "nonempty_where",
    "nonzero_1d",
    "on_numpy",
    "select_sorted",
    "sort_by_ray",
    "voxel_indices",
]
