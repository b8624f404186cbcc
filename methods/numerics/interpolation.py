"""Trilinear interpolation of vertex grids over the unit cube, and their resampling.

A grid stores values at the vertices of a regular lattice over the unit cube ``[0, 1]^3`` (the
field's box after :meth:`Field.normalize`): tensor ``[C, Rx, Ry, Rz]``, vertex ``(i, j, k)`` at
``(i / (Rx - 1), j / (Ry - 1), k / (Rz - 1))`` — i.e. in world coordinates vertex ``k`` sits at
``aabb_min + k * voxel`` with ``voxel = (aabb_max - aabb_min) / (R - 1)``. This is
``torch.nn.functional.grid_sample`` with ``align_corners=True``.

Two implementations of trilinear interpolation, equal to float tolerance (tested against the
slow :func:`trilinear_reference`): ``grid_sample`` (fastest on CPU for few channels) and an
explicit 8-corner ``gather`` (fastest forward+backward for many channels: its backward is one
row scatter-add instead of grid_sample's per-channel one). ``impl="auto"`` picks by channels.

Pure numerics shared by the grid encodings, the grid fields and their exact optical depth
(docs/design.md §4, §6); nothing here holds parameters.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

# ``trilinear(impl="auto")`` uses the 8-corner gather from this many channels up, grid_sample
# below: grid_sample wins on one channel, the gather on many (docs/design.md §10). The fields
# call :func:`gather_interpolate` directly with channels-last grids.
GATHER_MIN_CHANNELS = 8

# The 8 corners of a voxel as offsets (dx, dy, dz) in {0, 1}^3, x slowest.
CORNERS = tuple(itertools.product((0, 1), repeat=3))


def as_resolution(resolution) -> tuple[int, int, int]:
    """An int ``R`` or a 3-sequence of vertex counts per axis → ``(Rx, Ry, Rz)``, each ≥ 2."""
    if isinstance(resolution, int):
        res = (resolution,) * 3
    else:
        res = tuple(int(r) for r in resolution)
    if len(res) != 3 or min(res) < 2:
        raise ValueError(f"grid resolution must be an int or 3 ints, each >= 2, got {resolution!r}")
    return res


def check_grid(grid: Tensor, name: str = "grid") -> None:
    if grid.dim() != 4 or min(grid.shape[1:]) < 2:
        raise ValueError(
            f"{name} must be [C, Rx, Ry, Rz] with every R >= 2, got {tuple(grid.shape)}"
        )


def check_unit_points(u: Tensor, name: str = "u") -> None:
    if u.shape[-1] != 3:
        raise ValueError(f"{name} must be [..., 3] points, got {tuple(u.shape)}")


def inside_unit_box(u: Tensor) -> Tensor:
    """``[..., 3]`` normalised points → bool ``[...]``: inside the closed unit cube."""
    return (u.amin(dim=-1) >= 0.0) & (u.amax(dim=-1) <= 1.0)


def corner_indices_weights(u: Tensor, resolution) -> tuple[Tensor, Tensor]:
    """Flat vertex indices and trilinear weights of the 8 corners around each point.

    Args:
        u: ``[n, 3]`` normalised points; outside ``[0, 1]^3`` they are clamped to the border.
        resolution: ``(Rx, Ry, Rz)``.

    Returns:
        ``(idx [n, 8] long, w [n, 8])`` into the grid flattened as ``[Rx * Ry * Rz]`` (x slowest),
        corners in the order of :data:`CORNERS`; the weights sum to 1 and are differentiable
        in ``u``.
    """
    rx, ry, rz = as_resolution(resolution)
    scale = u.new_tensor([rx - 1, ry - 1, rz - 1])
    p = u.clamp(0.0, 1.0) * scale
    # The last voxel owns the upper face so the "+1" corner stays inside the grid.
    # (the corner index is piecewise constant in u: no graph for it, its gradient is 0)
    i0 = torch.minimum(p.detach().floor(), scale - 1.0)
    f = p - i0
    i0 = i0.long()
    base = (i0[:, 0] * ry + i0[:, 1]) * rz + i0[:, 2]
    offsets = torch.tensor(
        [(dx * ry + dy) * rz + dz for dx, dy, dz in CORNERS], device=u.device, dtype=torch.long
    )
    return base[:, None] + offsets, _CornerWeights.apply(f)


class _CornerWeights(torch.autograd.Function):
    """Trilinear weights ``w [n, 8]`` = x_i y_j z_k of the 8 corners from the fractional
    position ``f [n, 3]`` in the voxel, (x0, x1) = (1 - f_x, f_x) and so on.

    The backward (it runs when the points carry a gradient, e.g. opacity-inversion samples) is
    autograd's own arithmetic for the broadcast products written out on ``[n]`` columns (read
    in place, the result written into its columns: nothing transposed): the same products, and
    the same sums in the same order (the 4-term one over (i, j) in autograd's order, left to
    right; the others have 2 terms), so the same gradient to the bit, without the broadcast
    reductions over ``[n, 2, 2, 2]``. On the CPU both directions run these column products on
    numpy views (:func:`on_numpy`)."""

    @staticmethod
    def forward(ctx, f: Tensor) -> Tensor:
        if on_numpy(f):
            fn = f.detach().numpy()
            wl = np.stack([1.0 - fn, fn], axis=-1)  # [n, 3, 2]
            ctx.save_for_backward(torch.from_numpy(wl))
            return torch.from_numpy(np.stack(_corner_weight_columns(wl), axis=1))
        wl = torch.stack([1.0 - f, f], dim=-1)  # [n, 3, 2]: weight of the lower / upper vertex
        ctx.save_for_backward(wl)
        w = wl[:, 0, :, None, None] * wl[:, 1, None, :, None] * wl[:, 2, None, None, :]
        return w.reshape(-1, 8)

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:
        (wl,) = ctx.saved_tensors
        if on_numpy(grad) and not torch.is_grad_enabled():
            cols = _corner_weight_grad_columns(wl.numpy(), grad.numpy())
            return torch.from_numpy(np.stack(cols, axis=1))
        out = grad.new_empty(grad.shape[0], 3)
        for axis, col in enumerate(_corner_weight_grad_columns(wl, grad)):
            out[:, axis] = col
        return out


def on_numpy(x: Tensor) -> bool:
    """Whether column arithmetic on ``x`` runs on numpy views of its arrays: on the CPU, where
    numpy's elementwise operations on ``[n]`` columns are faster than torch's dispatch
    (reports/speed.md) and are the same IEEE operations, so the same values. The one switch
    for every CPU route; tests turn it off to compare the two."""
    return x.device.type == "cpu"


def _corner_weight_columns(wl) -> list:
    """:class:`_CornerWeights`'s forward on an array ``wl`` ``[n, 3, 2]``: the 8 weight
    columns (x_i y_j) z_k, corner 4 i + 2 j + k, the broadcast products' own order."""
    x, y, z = ((wl[:, axis, 0], wl[:, axis, 1]) for axis in range(3))
    a = [[x[i] * y[j] for j in (0, 1)] for i in (0, 1)]
    return [a[i][j] * z[k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]


def _corner_weight_grad_columns(wl, grad) -> list:
    """:class:`_CornerWeights`'s backward on arrays: the gradient's x, y, z columns."""
    (x0, x1), (y0, y1), (z0, z1) = ((wl[:, axis, 0], wl[:, axis, 1]) for axis in range(3))
    g = [grad[:, c] for c in range(8)]  # g[4 i + 2 j + k]: the corner (i, j, k)
    x, y = (x0, x1), (y0, y1)
    a = [[x[i] * y[j] for j in (0, 1)] for i in (0, 1)]  # the forward's x_i y_j
    # w = (x_i y_j) z_k: the gradient of x_i y_j, and of z_k (sum over i, j in order)
    ga = [[g[4 * i + 2 * j] * z0 + g[4 * i + 2 * j + 1] * z1 for j in (0, 1)] for i in (0, 1)]
    gz = [
        g[k] * a[0][0] + g[2 + k] * a[0][1] + g[4 + k] * a[1][0] + g[6 + k] * a[1][1]
        for k in (0, 1)
    ]
    gx = [ga[i][0] * y0 + ga[i][1] * y1 for i in (0, 1)]
    gy = [ga[0][j] * x0 + ga[1][j] * x1 for j in (0, 1)]
    # (x0, x1) = (1 - f_x, f_x): ∂/∂f_x = gx1 - gx0
    return [hi - lo for lo, hi in (gx, gy, gz)]


def gather_rows(flat: Tensor, idx: Tensor) -> Tensor:
    """``flat[idx]`` for ``flat`` ``[V, C]`` and integer ``idx`` of any shape → ``[*idx.shape,
    C]``, by one ``index_select``: the same values, faster on the CPU, and a backward
    (``index_add_``) that sums duplicate rows in index order at any thread count (advanced
    indexing's, ``index_put_`` with accumulate, sums them in a run-dependent order with more
    than one thread). Every parameter gather of the fields goes through it.

    One column (a density grid) is gathered as a 1-D tensor: the same values and the same
    backward sums as ``[V, 1]`` rows, with less dispatch."""
    if flat.shape[1] == 1:
        return flat.reshape(-1).index_select(0, idx.reshape(-1)).view(*idx.shape, 1)
    return flat.index_select(0, idx.reshape(-1)).view(*idx.shape, flat.shape[1])


def take_rows(flat: Tensor, idx: Tensor) -> Tensor:
    """:func:`gather_rows` without a gradient (the same values): on the CPU by numpy's
    ``take`` along rows, which copies a ``[V, C]`` table's rows faster than ``index_select``
    (ours_grid's backward regathers its samples' corner rows this way; reports/speed.md)."""
    if on_numpy(flat) and not (flat.requires_grad and torch.is_grad_enabled()):
        rows = np.take(flat.detach().numpy(), idx.reshape(-1).numpy(), axis=0)
        return torch.from_numpy(rows).view(*idx.shape, flat.shape[1])
    return gather_rows(flat, idx)


class GatherInterpolate(torch.autograd.Function):
    """``out[n, c] = Σ_k w[n, k] · flat[idx[n, k], c]``.

    Forward with ``embedding_bag`` (weighted sum of rows without materialising the
    ``[n, 8, C]`` gather, for contiguous channels-last ``flat``), backward
    with one ``index_add_`` scatter of ``w · grad`` rows (faster than ``embedding_bag``'s
    sort-based backward). Gradients flow to ``flat`` and to ``w`` (hence to the points);
    ``idx`` is integer. Tested against the reference and with gradcheck.
    """

    @staticmethod
    def forward(ctx, flat: Tensor, idx: Tensor, w: Tensor) -> Tensor:
        ctx.save_for_backward(flat, idx, w)
        return F.embedding_bag(idx, flat, per_sample_weights=w, mode="sum")

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        flat, idx, w = ctx.saved_tensors
        grad_flat = grad_w = None
        if ctx.needs_input_grad[0]:
            rows = (w[..., None] * grad_out[:, None, :]).reshape(-1, grad_out.shape[1])
            grad_flat = torch.zeros(flat.shape, dtype=flat.dtype, device=flat.device)
            if flat.shape[1] == 1:  # one column as a 1-D scatter: the same sums, ~2x faster
                grad_flat.view(-1).index_add_(0, idx.reshape(-1), rows.view(-1))
            else:
                grad_flat.index_add_(0, idx.reshape(-1), rows)
        if ctx.needs_input_grad[2]:
            grad_w = torch.einsum("nc,nkc->nk", grad_out, take_rows(flat, idx))
        return grad_flat, None, grad_w


def gather_interpolate(flat: Tensor, idx: Tensor, w: Tensor) -> Tensor:
    """Interpolate channels-last vertex values ``flat`` ``[V, C]`` with corner indices / weights
    ``[n, 8]`` from :func:`corner_indices_weights` → ``[n, C]`` (share one ``idx, w`` between
    several grids of the same resolution). Fastest with ``flat`` contiguous: store
    multi-channel grids as ``[Rx, Ry, Rz, C]`` and pass ``grid.reshape(-1, C)``."""
    if flat.dim() != 2 or idx.shape != w.shape or idx.shape[-1] != len(CORNERS):
        raise ValueError(
            f"gather_interpolate: flat must be [V, C], idx and w [n, 8]; got "
            f"{tuple(flat.shape)}, {tuple(idx.shape)}, {tuple(w.shape)}"
        )
    return GatherInterpolate.apply(flat, idx, w.to(flat.dtype))


def trilinear_gather(grid: Tensor, u: Tensor) -> Tensor:
    """Trilinear interpolation by an explicit 8-corner gather. ``grid`` ``[C, Rx, Ry, Rz]``,
    ``u`` ``[n, 3]`` → ``[n, C]``."""
    idx, w = corner_indices_weights(u, grid.shape[1:])
    flat = grid.reshape(grid.shape[0], -1).t()
    return gather_interpolate(flat if grid.shape[0] == 1 else flat.contiguous(), idx, w)


def channels_first(grid_cl: Tensor) -> Tensor:
    """``[Rx, Ry, Rz, C]`` (channels-last storage) → ``[C, Rx, Ry, Rz]`` view."""
    return grid_cl.permute(3, 0, 1, 2)


def channels_last(grid: Tensor) -> Tensor:
    """``[C, Rx, Ry, Rz]`` → contiguous ``[Rx, Ry, Rz, C]``."""
    return grid.permute(1, 2, 3, 0).contiguous()


def trilinear_grid_sample(grid: Tensor, u: Tensor) -> Tensor:
    """Trilinear interpolation with ``grid_sample(align_corners=True)``. ``grid``
    ``[C, Rx, Ry, Rz]``, ``u`` ``[n, 3]`` → ``[n, C]``.

    grid_sample reads a ``[N, C, D, H, W]`` volume with coordinates ordered ``(W, H, D)``; the
    grid is passed as is (D = x, H = y, W = z) and the coordinates reversed to ``(z, y, x)``.
    """
    coords = (u.flip(-1) * 2.0 - 1.0).reshape(1, -1, 1, 1, 3)
    out = F.grid_sample(
        grid[None], coords, mode="bilinear", padding_mode="border", align_corners=True
    )
    return out.reshape(grid.shape[0], -1).t()


def trilinear(grid: Tensor, u: Tensor, impl: str = "auto") -> Tensor:
    """Trilinear interpolation of vertex values.

    Args:
        grid: ``[C, Rx, Ry, Rz]`` vertex values over the unit cube.
        u: ``[..., 3]`` normalised points (``Field.normalize``); points outside the cube read
            the border (callers that need zero outside mask with :func:`inside_unit_box`).
        impl: ``"grid_sample"``, ``"gather"`` or ``"auto"`` (by channel count, see
            :data:`GATHER_MIN_CHANNELS`).

    Returns:
        ``[..., C]``.

    Example:
        >>> g = torch.arange(8.0).reshape(1, 2, 2, 2)   # value 4x + 2y + z at the corners
        >>> trilinear(g, torch.tensor([[0.5, 0.25, 1.0]]))
        tensor([[3.5000]])
    """
    check_grid(grid)
    check_unit_points(u)
    if impl == "auto":
        impl = "gather" if grid.shape[0] >= GATHER_MIN_CHANNELS else "grid_sample"
    flat_u = u.reshape(-1, 3).to(grid.dtype)
    if impl == "gather":
        out = trilinear_gather(grid, flat_u)
    elif impl == "grid_sample":
        out = trilinear_grid_sample(grid, flat_u)
    else:
        raise ValueError(f"trilinear impl must be 'auto', 'gather' or 'grid_sample', got {impl!r}")
    return out.reshape(*u.shape[:-1], grid.shape[0])


def trilinear_reference(grid: Tensor, u: Tensor) -> Tensor:
    """Slow, obviously-correct trilinear interpolation (a Python loop over points and corners).

    ``grid`` ``[C, Rx, Ry, Rz]``, ``u`` ``[n, 3]`` in ``[0, 1]^3`` → ``[n, C]``. For tests.
    """
    check_grid(grid)
    res = grid.shape[1:]
    out = []
    for point in u.tolist():
        pos = [min(max(c, 0.0), 1.0) * (r - 1) for c, r in zip(point, res, strict=True)]
        lo = [min(int(math.floor(p)), r - 2) for p, r in zip(pos, res, strict=True)]
        frac = [p - i for p, i in zip(pos, lo, strict=True)]
        acc = torch.zeros(grid.shape[0], dtype=grid.dtype)
        for corner in CORNERS:
            weight = 1.0
            for axis in range(3):
                weight *= frac[axis] if corner[axis] else 1.0 - frac[axis]
            i, j, k = (lo[a] + corner[a] for a in range(3))
            acc = acc + weight * grid[:, i, j, k]
        out.append(acc)
    return torch.stack(out) if out else grid.new_zeros(0, grid.shape[0])


def upsample_grid(grid: Tensor, resolution) -> Tensor:
    """Resample vertex values to a new resolution by trilinear interpolation (align_corners).

    Every new vertex takes the old interpolated field's value at its position. When each axis
    is *nested*, ``(R_new - 1)`` a multiple of ``(R_old - 1)`` (see :func:`is_nested`), the old
    vertex planes are a subset of the new ones and the trilinear field is reproduced exactly
    everywhere; otherwise it is reproduced at the new vertices only.

    ``grid`` ``[C, Rx, Ry, Rz]`` → ``[C, *resolution]``.
    """
    check_grid(grid)
    res = as_resolution(resolution)
    return F.interpolate(grid[None], size=res, mode="trilinear", align_corners=True)[0]


def is_nested(old, new) -> bool:
    """True when a grid of ``new`` vertices contains every vertex plane of one of ``old``."""
    pairs = zip(as_resolution(old), as_resolution(new), strict=True)
    return all((n - 1) % (o - 1) == 0 for o, n in pairs)


__all__ = [
    "CORNERS",
    "GATHER_MIN_CHANNELS",
    "GatherInterpolate",
    "as_resolution",
    "channels_first",
    "channels_last",
    "check_grid",
    "check_unit_points",
    "corner_indices_weights",
    "gather_interpolate",
    "gather_rows",
    "inside_unit_box",
    "is_nested",
    "trilinear",
    "trilinear_gather",
    "trilinear_grid_sample",
    "trilinear_reference",
    "upsample_grid",
]
