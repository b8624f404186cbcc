"""The cubic σ on each kept segment of the grid optical depth, and what it answers.

What: inside one voxel the trilinear σ restricted to a ray is a cubic in the segment's own
fraction u ∈ [0, 1]; :func:`segment_cubics` reads it once from the voxel's 8 corners (with a
hand-written backward, :class:`_CornerCubic`), and Λ inside the segment (its antiderivative),
σ, and the inverse (the quartic Λ(u) = τ, :func:`invert_in_segments`) are evaluated from it
without reading the grid again. Why: one read of 8 corners serves every query of a render.
Invariant: the cubic is linear in the corner values, its backward is autograd's own arithmetic
for it (the same bits), and Λ at a segment's end is the same expression the build sums, so
Λ there equals the next cumulative sum bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from nvsbench.methods.numerics.interpolation import gather_rows, take_rows
from nvsbench.methods.numerics.newton import safeguarded_newton
from nvsbench.methods.numerics.numpy_route import column_list, columns, flat_index
from nvsbench.methods.numerics.voxel_crossing import unit_rays
from nvsbench.methods.rays import Rays

# Safeguarded Newton for the quartic Λ(s) = τ inside one segment: stop when the residual is
# below INVERT_TOL · max(1, τ) (or below a few ulps of the dtype, whichever is larger) or after
# INVERT_MAX_ITERS iterations (bisection alone would need ~52 to reach float64 resolution).
INVERT_TOL = 1e-12
INVERT_ULPS = 8.0
INVERT_MAX_ITERS = 60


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
    od = unit_rays(rays, aabb).index_select(0, ray)
    # an integer index enters the float arithmetic as torch's promotion does: cast first
    fidx = [i.to(od.dtype) for i in index]

    def coordinates(od, a, b, *fidx):  # ξ_a and ξ' along x, y, z
        out = []
        for axis in range(3):
            o_a, d_a = od[:, axis], od[:, 3 + axis]
            xi_a = (o_a + a * d_a) * (res[axis] - 1) - fidx[axis]
            xi_b = (o_a + b * d_a) * (res[axis] - 1) - fidx[axis]
            out += [xi_a, xi_b - xi_a]
        return out

    # six contiguous columns: the cubic's forward and backward read each of them several times
    coords = column_list(coordinates, od, a.detach(), b.detach(), *fidx)
    corner = flat_index(index, res)  # each voxel's (0, 0, 0) corner
    ry, rz = res[1], res[2]
    offsets = torch.tensor(
        [dx * ry * rz + dy * rz + dz for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)],
        device=ray.device,
    )
    # [k, 8], (dx, dy, dz) row-major
    v = gather_rows(vertex_sigma.reshape(-1, 1), corner[:, None] + offsets).view(-1, 8)
    return _CornerCubic.apply(v, *coords)


class _CornerCubic(torch.autograd.Function):
    """The cubic ``[k, 4]`` of each segment from its voxel's corner values ``v`` ``[k, 8]``
    ((dx, dy, dz) row-major) and its voxel coordinates ξ_a + u ξ' along x, y, z (``[k]``
    each; only ``v`` gets a gradient).

    The coefficients are linear in ``v``; the backward is the transposed chain written out,
    the very products and sums autograd forms from the forward (each intermediate's gradient
    is a sum of at most two terms, so their order does not matter and the gradient is the
    same to the bit), without the graph of ~40 small operations. Both directions are column
    arithmetic (:func:`~methods.numerics.numpy_route.columns`: numpy views on the CPU)."""

    @staticmethod
    def forward(ctx, v, xa, xs, ya, ys, za, zs):
        ctx.save_for_backward(xa, xs, ya, ys, za, zs)
        return columns(_corner_cubic_columns, v, xa, xs, ya, ys, za, zs)

    @staticmethod
    def backward(ctx, grad):
        if torch.is_grad_enabled():  # a graph of the backward asked for: tensors only
            grad_v = torch.stack(_corner_cubic_grad_columns(grad, *ctx.saved_tensors), dim=1)
        else:
            grad_v = columns(_corner_cubic_grad_columns, grad, *ctx.saved_tensors)
        return grad_v, *(None,) * 6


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


def fraction(offset: Tensor, length: Tensor) -> Tensor:
    """``offset / length``, 0 on zero-length segments (where ``offset`` is 0 too)."""
    return offset / torch.where(length > 0, length, torch.ones_like(length))


def cubic_antiderivative(c, u: Tensor) -> Tensor:
    """∫_0^u Σ_p c_p v^p dv by Horner, ``c`` = (c0, c1, c2, c3)."""
    c0, c1, c2, c3 = c
    return u * (c0 + u * (c1 / 2 + u * (c2 / 3 + u * (c3 / 4))))


def lam_in_segment(cum: Tensor, k: Tensor, a_k: Tensor, e_k: Tensor, c, t: Tensor) -> Tensor:
    """Λ(t) in segment ``k`` = ``[a_k, e_k]`` with cubic ``c`` (t ≥ a_k): cum_k + L ∫_0^u σ =
    cum_k + L (c0 u + c1 u²/2 + c2 u³/3 + c3 u⁴/4), u = (min(t, e_k) - a_k) / L (σ ≡ 0 past the
    segment's end up to the next one)."""
    length = e_k - a_k
    u = fraction(torch.minimum(e_k, t) - a_k, length)
    return torch.gather(cum, 1, k) + length * cubic_antiderivative(c, u)


def sigma_in_segment(a_k: Tensor, e_k: Tensor, c, t: Tensor) -> Tensor:
    """σ(t) from segment ``[a_k, e_k]``'s cubic ``c``, 0 outside it (or where it is empty)."""
    length = e_k - a_k
    u = fraction(t - a_k, length)
    c0, c1, c2, c3 = c
    sigma = c0 + u * (c1 + u * (c2 + u * c3))
    return torch.where((t >= a_k) & (t <= e_k) & (length > 0), sigma, torch.zeros_like(sigma))


def invert_in_segments(c, length: Tensor, target: Tensor, tau: Tensor) -> Tensor:
    """The fraction u ∈ [0, 1] with L ∫_0^u σ = ``target`` in segments of length ``length``
    and cubic ``c`` (all ``[n, q]``; no gradient), to :data:`INVERT_TOL` · max(1, target) or
    a few ulps (of the segments' dtype) of ``tau``, the level from the origin, by
    :func:`quartic_root`."""
    tol = torch.clamp(
        INVERT_TOL * target.abs().clamp_min(1.0),
        min=INVERT_ULPS * torch.finfo(length.dtype).eps * tau.abs().clamp_min(1.0),
    )
    return quartic_root(tuple(ci * length for ci in c), target, tol)


def quartic_root(s, target: Tensor, tol: Tensor) -> Tensor:
    """Solve ``P(u) = u (p1 + u (p2 + u (p3 + u p4))) = target`` for ``u`` in [0, 1], where
    ``P' = s0 + u (s1 + u (s2 + u s3)) ≥ 0`` (``s`` = (s0, s1, s2, s3), so p_k = s_(k-1) / k):
    safeguarded Newton (:func:`~methods.numerics.newton.safeguarded_newton`) from the linear
    guess target / P(1) until ``|P(u) - target| ≤ tol`` or :data:`INVERT_MAX_ITERS` steps,
    element-wise; converged elements leave the iteration (most do within 2 steps)."""
    s0, s1, s2, s3 = s
    p = (s0, s1 / 2, s2 / 3, s3 / 4)
    total = p[0] + p[1] + p[2] + p[3]
    u = (target / total.clamp_min(torch.finfo(target.dtype).tiny)).clamp(0.0, 1.0)
    u0, *cols, tol = (x.detach().reshape(-1) for x in (u, *p, *s, target, tol))
    lo, hi = torch.zeros_like(u0), torch.ones_like(u0)
    root = safeguarded_newton(
        _quartic, u0, lo, hi, tol, max_iters=INVERT_MAX_ITERS, columns=tuple(cols)
    )
    return root.view(u.shape)


def _quartic(u, p1, p2, p3, p4, s0, s1, s2, s3, target):
    """:func:`quartic_root`'s residual P(u) - target and slope P'(u) (operator arithmetic)."""
    return u * (p1 + u * (p2 + u * (p3 + u * p4))) - target, s0 + u * (s1 + u * (s2 + u * s3))


__all__ = [
    "INVERT_MAX_ITERS",
    "INVERT_TOL",
    "INVERT_ULPS",
    "SegmentCubics",
    "cubic_antiderivative",
    "invert_in_segments",
    "lam_in_segment",
    "quartic_root",
    "segment_cubics",
    "sigma_in_segment",
]
