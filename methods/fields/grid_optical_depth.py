"""Exact optical depth of a dense grid of non-negative vertex densities (docs/design.md §5).

What: the density is ``σ(x) = trilinear(v)(x)`` inside the box (zero outside) with vertex
values ``v ≥ 0``, a cubic along a ray inside each voxel, and

    Λ(t) = ∫_0^t σ(o + s d) ds = cum_k + ∫_{start_k}^{min(t, end_k)} σ

over the kept segments of :mod:`methods.fields.grid_segments` (``k`` the last one starting at
or before ``t``, by ``searchsorted``; ``cum_k`` the sum of those before it), each integrated
from its cubic (:mod:`methods.fields.grid_cubics`). The inverse (:meth:`GridOpticalDepth.
invert`) is ``searchsorted`` on the cumulative Λ, then the quartic Λ(s) = τ inside the segment
found. Why: shared by every grid field that interpolates activated vertex values (ours_grid,
Plenoxels, DVGO configured activate-then-interpolate), which gain the
:class:`~methods.fields.base.ExactOpticalDepth` capability from :class:`ExactGridOpticalDepth`;
one structure per render serves every query and inversion. Invariant: Λ equals the integral
of every crossing segment to rounding (tested against a dense reference and Simpson in the
tests), and a ray without a kept segment gets no row: its values are filled in, the same bits.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from nvsbench.methods.fields.base import RayOpticalDepth
from nvsbench.methods.fields.grid_cubics import (
    SegmentCubics,
    invert_in_segments,
    lam_in_segment,
    sigma_in_segment,
)
from nvsbench.methods.fields.grid_segments import build_segments
from nvsbench.methods.rays import Rays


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


class GridOpticalDepth(RayOpticalDepth):
    """Exact Λ along fixed rays, the per-ray segment structure built once for many queries.

    An opacity-inversion render asks for Λ at the ray ends, inverts it and asks again at the
    samples; building the segments and their cumulative Λ once (with the gradient) serves all.

    Args:
        vertex_sigma: ``[Rx, Ry, Rz]`` non-negative vertex densities over ``aabb`` (the
            gradient flows into it). A voxel whose corners are all 0 is structure, not a
            value: the derivative with respect to those vertex values is 0 there (one-sided
            at 0; with a ReLU or a mask in front the parameters' gradient is 0 there either
            way).
        aabb: ``[2, 3]``.
        rays: ``n_rays`` rays (unit directions, so ``t`` is a distance).
        skip_empty_rays: rows only for the rays with a kept segment (:meth:`live`).
    """

    def __init__(
        self, vertex_sigma: Tensor, aabb: Tensor, rays: Rays, *, skip_empty_rays: bool = True
    ):
        _check_vertex_sigma(vertex_sigma)
        super().__init__(rays)
        self.vertex_sigma, self.aabb = vertex_sigma, aabb.to(vertex_sigma)
        self._built = build_segments(vertex_sigma, self.aabb, rays, compact=skip_empty_rays)

    def live(self) -> _LiveRows | None:
        """The rays with a kept segment and their rows of the structure (:class:`_LiveRows`),
        or None when every ray has a row (every ray has a kept segment, or
        ``skip_empty_rays`` is False).

        A ray without one crosses only voxels whose 8 vertex values are 0: its Λ and σ are 0
        everywhere and, in this structure, independent of the vertex values (gradient 0), so
        it gets no row, and the queries fill its values in instead of computing them (on a
        trained scene, most rays that miss the object)."""
        return None if self._built.rows is None else self._rows()

    def _rows(self) -> _LiveRows:
        """The built rows, whether for every ray (``idx`` None) or for the live ones only:
        the queries compute on these and fill the rest in."""
        b = self._built
        return _LiveRows(b.rows, b.start, b.end, b.cum, b.coef)

    def __call__(self, t: Tensor) -> Tensor:
        """Λ(t) = ∫_0^t σ from each ray's origin, ``t`` ``[n_rays, n]`` ≥ 0 (negatives clamped
        to 0) → ``[n_rays, n]``, non-decreasing in ``t``."""
        _check_rays_t(self.rays, t)
        t = t.clamp_min(0.0)
        r = self._rows()
        return r.fill(_lam_at(*r.structure, r.rows(t)), t.shape)

    @torch.no_grad()
    def density(self, t: Tensor) -> Tensor:
        """σ(t) ``[n_rays, n]`` from the kept segments' cubics (0 between them)."""
        _check_rays_t(self.rays, t)
        t = t.detach()
        r = self._rows()
        return r.fill(_density(r.start, r.end, r.coef, r.rows(t)), t.shape)

    def with_density(self, t: Tensor) -> tuple[Tensor, Tensor]:
        """``(Λ(t), σ(t))`` as :meth:`__call__` and :meth:`density` give them, from one segment
        lookup and one read of the cubics (σ without gradient)."""
        _check_rays_t(self.rays, t)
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
    ) -> tuple[Tensor, Tensor, Tensor]:
        """``t = invert(tau, near, far)`` and ``with_density(t)``, the same values to the bit:
        Λ and σ at ``t`` are read from the segments the inverse ended in (searched again only
        where ``t`` left them), and ``lam_near`` (Λ(near) ``[n_rays]`` as :meth:`__call__`
        gives it), when passed, is not computed again."""
        _check_rays_t(self.rays, tau, "tau")
        t, found = self._invert_rows(tau, near, far, lam_near)
        r = self._rows()
        lam, sigma = _lam_and_density(*r.structure, r.rows(t), found)
        return t, r.fill(lam, t.shape), r.fill(sigma, t.shape)

    @torch.no_grad()
    def _invert_rows(self, tau, near, far, lam_near):
        """:meth:`invert`, and where each live row's search ended (see :func:`_invert`)."""
        live = self.live()
        if live is None:
            return _invert(*self._rows().structure, tau, near, far, lam_near)
        # a ray without density: what the search below gives it (segment 0, [0, 0], t = 0,
        # or far where τ > Λ = 0), clamped to [near, far] alike
        t = torch.where(tau > 0, far[:, None].expand_as(tau), torch.zeros_like(tau))
        t = torch.minimum(torch.maximum(t, near[:, None]), far[:, None])
        i = live.idx
        rows = [x.index_select(0, i) for x in (tau, near, far)]
        inv, found = _invert(
            *live.structure, *rows, None if lam_near is None else lam_near.index_select(0, i)
        )
        return t.index_copy_(0, i, inv), found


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


def _lam_at(start: Tensor, end: Tensor, cum: Tensor, coef: SegmentCubics, t: Tensor) -> Tensor:
    """Λ(t) on the structure's rows: the last segment starting at or before t (segment 0
    starts at the origin); past its end σ ≡ 0 up to the next one, so the partial integral
    stops at the end."""
    k, a_k, e_k = _segment_of(start, end, t)
    return lam_in_segment(cum, k, a_k, e_k, coef.at(k), t)


def _density(start: Tensor, end: Tensor, coef: SegmentCubics, t: Tensor) -> Tensor:
    """σ(t) (no gradient) from the cubics of the structure ``start``, ``end``, ``coef``."""
    k, a_k, e_k = _segment_of(start.detach(), end.detach(), t)
    return sigma_in_segment(a_k, e_k, coef.detach().at(k), t)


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
    lam = lam_in_segment(cum, k, a_k, e_k, c, clamped)
    with torch.no_grad():
        # at t < 0 the segment differs from density's, but both give σ = 0 there
        c = tuple(ci.detach() for ci in c)
        return lam, sigma_in_segment(a_k, e_k, c, t.detach())


@torch.no_grad()
def _invert(start, end, cum, coef, tau, near, far, lam_near=None):
    """:meth:`GridOpticalDepth.invert` on the rays of ``start``, ``end``, ``cum``, ``coef`` (all
    of them, or the live ones with their ``tau``, ``near``, ``far``, ``lam_near``) → ``t`` and
    ``(j, start_j, end_j)``, the segment each search ended in."""
    start, end, cum, coef = start.detach(), end.detach(), cum.detach(), coef.detach()
    if lam_near is None:
        near_t = near.to(start.dtype)[:, None].clamp_min(0.0)
        lam_near = _lam_at(start, end, cum, coef, near_t)
    else:
        lam_near = lam_near.detach()[:, None]
    tau = tau + lam_near  # from the origin on
    # Segment j covers [start_j, end_j]; take the first with cum[j + 1] >= tau (the packed
    # segments are known to lie in the box: nothing is re-tested here).
    j = torch.searchsorted(cum[:, 1:].contiguous(), tau.contiguous(), right=False)
    j = j.clamp(0, start.shape[1] - 1)
    a, b = torch.gather(start, 1, j), torch.gather(end, 1, j)
    # Λ(a + u L) = base + L P(u) with P(u) = ∫_0^u σ(a + v L) dv, P'(u) = σ(a + u L)
    length = b - a
    u = invert_in_segments(coef.at(j), length, tau - torch.gather(cum, 1, j), tau)
    t = a + u * length
    # τ above the total along the ray: no solution, the ray ends at far.
    t = torch.where(tau > cum[:, -1:], far[:, None].expand_as(t), t)
    t = torch.minimum(torch.maximum(t, near[:, None]), far[:, None])
    return t, (j, a, b)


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


__all__ = ["ExactGridOpticalDepth", "GridOpticalDepth"]
