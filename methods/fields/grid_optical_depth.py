"""Exact optical depth of a dense grid of non-negative vertex densities (docs/design.md §5).

The density is ``σ(x) = trilinear(v)(x)`` inside the box (zero outside) with vertex values
``v ≥ 0``, a cubic along a ray inside each voxel, integrated exactly by 2-point Gauss–Legendre
per crossing segment (:mod:`methods.numerics.voxel_crossing`). Shared by every grid field that
interpolates activated vertex values (ours_grid, Plenoxels, DVGO configured
activate-then-interpolate), which gain the :class:`~methods.fields.base.ExactOpticalDepth`
capability from :class:`ExactGridOpticalDepth`.

    Λ(t) = ∫_0^t σ(o + s d) ds = Σ_{segments below t} GL2(segment) + GL2([s_k, t])

where ``s_k`` is the last crossing ≤ t (``searchsorted``). Inversion
(:meth:`GridOpticalDepth.invert`) finds the segment by ``searchsorted`` on the cumulative Λ,
recovers the cubic from 4 interior samples and solves the quartic Λ(s) = τ by safeguarded
Newton (bisection fallback).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from nvsbench.methods.fields.base import RayOpticalDepth
from nvsbench.methods.numerics.interpolation import inside_unit_box, trilinear
from nvsbench.methods.numerics.voxel_crossing import gl2_integral, grid_sigma, voxel_crossings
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


def _cumulative(
    vertex_sigma: Tensor, aabb: Tensor, rays: Rays, occupied=None
) -> tuple[Tensor, Tensor]:
    """Crossings ``s`` ``[n, K]`` and Λ at them ``[n, K]`` (Λ(s_0 = 0) = 0).

    ``occupied`` (world points ``[..., 3]`` → bool), when given, must be False only where σ ≡ 0
    (e.g. a voxel whose 8 vertices are pruned): segments whose midpoint it rejects are not
    integrated. A crossing segment lies in one voxel, so its midpoint decides for all of it.
    """
    s = voxel_crossings(rays, aabb, vertex_sigma.shape)
    a, b = s[:, :-1], s[:, 1:]
    o, d = rays.origins[:, None, :], rays.directions[:, None, :]
    # Segments of zero length or outside the box contribute exactly 0: not evaluated.
    mid = o + (0.5 * (a + b))[..., None] * d
    u_mid = (mid - aabb[0]) / (aabb[1] - aabb[0])
    skip = (b <= a) | ~inside_unit_box(u_mid)
    if occupied is not None:
        keep = (~skip).nonzero(as_tuple=True)
        skip = skip.index_put(keep, ~occupied(mid[keep]))
    seg = gl2_integral(vertex_sigma, aabb, o, d, a, b, skip)
    cum = torch.cat([seg.new_zeros(seg.shape[0], 1), torch.cumsum(seg, dim=1)], dim=1)
    return s, cum


class GridOpticalDepth(RayOpticalDepth):
    """Exact Λ along fixed rays, the per-ray crossing structure built once for many queries.

    An opacity-inversion render asks for Λ at the ray ends, inverts it and asks again at the
    samples; building the crossings and their cumulative Λ once (with the gradient) serves all.

    Args:
        vertex_sigma: ``[Rx, Ry, Rz]`` non-negative vertex densities over ``aabb`` (the
            gradient flows into it).
        aabb: ``[2, 3]``.
        rays: ``n_rays`` rays (unit directions, so ``t`` is a distance).
        occupied: optional test of world points that is False only where σ ≡ 0
            (see :func:`_cumulative`); such segments are skipped.
    """

    def __init__(self, vertex_sigma: Tensor, aabb: Tensor, rays: Rays, occupied=None):
        _check_vertex_sigma(vertex_sigma)
        super().__init__(rays)
        self.vertex_sigma, self.aabb = vertex_sigma, aabb.to(vertex_sigma)
        self.s, self.cum = _cumulative(vertex_sigma, self.aabb, rays, occupied)

    def __call__(self, t: Tensor) -> Tensor:
        """Λ(t) = ∫_0^t σ from each ray's origin, ``t`` ``[n_rays, n]`` ≥ 0 (negatives clamped
        to 0) → ``[n_rays, n]``, non-decreasing in ``t``."""
        _check_rays_t(self.rays, t)
        return self._at(self.vertex_sigma, self.s, self.cum, t.clamp_min(0.0))

    def _at(self, vertex_sigma, s, cum, t):
        k = torch.searchsorted(s, t.detach().contiguous(), right=True) - 1
        k = k.clamp(0, s.shape[1] - 1)
        s_k = torch.gather(s, 1, k)
        o, d = self.rays.origins[:, None, :], self.rays.directions[:, None, :]
        return torch.gather(cum, 1, k) + gl2_integral(vertex_sigma, self.aabb, o, d, s_k, t)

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
        vertex_sigma, aabb, rays = self.vertex_sigma.detach(), self.aabb, self.rays
        s, cum = self.s.detach(), self.cum.detach()
        near_t = near.to(s.dtype)[:, None].clamp_min(0.0)
        tau = tau + self._at(vertex_sigma, s, cum, near_t)  # from the origin from here on
        n_seg = s.shape[1] - 1
        # Segment j covers [s_j, s_{j+1}]; take the first with cum[j + 1] >= tau.
        j = torch.searchsorted(cum[:, 1:].contiguous(), tau.contiguous(), right=False)
        j = j.clamp(0, n_seg - 1)
        a, b = torch.gather(s, 1, j), torch.gather(s, 1, j + 1)
        base = torch.gather(cum, 1, j)
        length = b - a
        # The cubic σ(a + u L), u in [0, 1], from 4 interior samples (Lagrange → monomials).
        nodes = torch.tensor(CUBIC_NODES, dtype=s.dtype, device=s.device)
        vander = nodes[:, None] ** torch.arange(4, dtype=s.dtype, device=s.device)
        o, d = rays.origins[:, None, None, :], rays.directions[:, None, None, :]
        x = o + (a[..., None] + nodes * length[..., None])[..., None] * d
        coef = torch.linalg.solve(vander, grid_sigma(vertex_sigma, aabb, x)[..., None])[..., 0]
        # P(u) = ∫_0^u σ(a + v L) dv / 1 (monomial antiderivative), Λ(a + u L) = base + L P(u).
        anti = coef / torch.arange(1, 5, dtype=s.dtype, device=s.device)
        target = tau - base

        def residual(u):
            pw = u[..., None] ** torch.arange(1, 5, dtype=s.dtype, device=s.device)
            return length * (anti * pw).sum(-1) - target

        def slope(u):
            pw = u[..., None] ** torch.arange(0, 4, dtype=s.dtype, device=s.device)
            return length * (coef * pw).sum(-1)

        total = length * anti.sum(-1)
        u = (target / total.clamp_min(torch.finfo(s.dtype).tiny)).clamp(0.0, 1.0)
        lo, hi = torch.zeros_like(u), torch.ones_like(u)
        tol = torch.clamp(
            INVERT_TOL * target.abs().clamp_min(1.0),
            min=INVERT_ULPS * torch.finfo(s.dtype).eps * tau.abs().clamp_min(1.0),
        )
        for _ in range(INVERT_MAX_ITERS):
            f = residual(u)
            if bool((f.abs() <= tol).all()):
                break
            lo = torch.where(f < 0, u, lo)
            hi = torch.where(f > 0, u, hi)
            g = slope(u)
            newton = u - f / torch.where(g > 0, g, torch.ones_like(g))
            ok = (g > 0) & (newton > lo) & (newton < hi)
            u = torch.where(f.abs() <= tol, u, torch.where(ok, newton, 0.5 * (lo + hi)))
        t = a + u * length
        # τ above the total along the ray: no solution, the ray ends at far.
        t = torch.where(tau > cum[:, -1:], far[:, None].expand_as(t), t)
        return torch.minimum(torch.maximum(t, near[:, None]), far[:, None])


class ExactGridOpticalDepth:
    """The :class:`~methods.fields.base.ExactOpticalDepth` capability for a grid field whose σ
    is the trilinear interpolation of its non-negative ``vertex_sigma()`` over ``aabb`` (0
    outside), with ``occupied(x)`` False only where σ ≡ 0. Mixed into ours_grid, Plenoxels and
    DVGO (activate-then-interpolate), so all three integrate, skip and invert the same way."""

    def optical_depth_along(self, rays: Rays) -> GridOpticalDepth:
        """Exact Λ along ``rays``, crossings built once for several queries and inversions;
        voxels where ``occupied`` is False are not integrated."""
        return GridOpticalDepth(self.vertex_sigma(), self.aabb, rays, occupied=self.occupied)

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
    "CUBIC_NODES",
    "ExactGridOpticalDepth",
    "GridOpticalDepth",
    "INVERT_MAX_ITERS",
    "INVERT_TOL",
    "grid_optical_depth",
    "invert_grid_optical_depth",
    "simpson_optical_depth",
]
