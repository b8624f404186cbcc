"""A piecewise-linear density spline along rays: σ, its exact optical depth and its inverse.

Knots ``knots_t`` ``[n_rays, K]`` (increasing) carry densities ``knots_sigma`` ``[n_rays, K]``
(≥ 0); σ is linear between knots and 0 outside them. Its optical depth Λ is piecewise quadratic
and is inverted in closed form: the per-segment quadratic is solved with the cancellation-free
root s = 2Δ / (σ_a + sqrt(σ_a² + 2 m Δ)), which degrades gracefully to the linear Δ/σ_a as the
slope m → 0 (no separate branch needed).

:func:`invert_spline` returns the *generalised inverse* that the estimators want on flat
stretches (empty space): for τ > 0 the first t with Λ(t) ≥ τ; for τ = 0 the first t where Λ
starts to rise, so an opacity level 0 lands where matter begins, not at the first knot.

Pure numerics (docs/design.md §5), shared by the opacity-inversion integrators (their density
spline) and the 1D field (its closed-form inverse).
"""

from __future__ import annotations

import torch
from torch import Tensor

# Denominator guard of the stable quadratic root: only reached when σ_a = 0 and m·Δ = 0, i.e. a
# flat empty segment with Δ = 0, whose root is s = 0 whatever the guard.
ROOT_DENOM_MIN = 1e-30


def _check_spline(knots_t: Tensor, knots_sigma: Tensor) -> None:
    if knots_t.ndim != 2 or knots_sigma.shape != knots_t.shape or knots_t.shape[-1] < 2:
        raise ValueError(
            f"knots_t and knots_sigma must both be [n_rays, K >= 2]; got {tuple(knots_t.shape)}, "
            f"{tuple(knots_sigma.shape)}"
        )


def spline_knot_depth(knots_t: Tensor, knots_sigma: Tensor) -> Tensor:
    """Λ ``[n_rays, K]`` of the piecewise-linear density at its knots, Λ(knots_t[:, 0]) = 0."""
    _check_spline(knots_t, knots_sigma)
    inc = 0.5 * (knots_sigma[:, 1:] + knots_sigma[:, :-1]) * (knots_t[:, 1:] - knots_t[:, :-1])
    return torch.cat([inc.new_zeros(inc.shape[0], 1), torch.cumsum(inc, -1)], -1)


def _spline_segment(knots_t: Tensor, t: Tensor):
    k = torch.searchsorted(knots_t.detach().contiguous(), t.detach().contiguous(), right=True) - 1
    k = k.clamp(0, knots_t.shape[-1] - 2)
    t_a = knots_t.gather(-1, k)
    h = knots_t.gather(-1, k + 1) - t_a
    s = torch.minimum((t - t_a).clamp_min(0.0), h)
    return k, s, h


def _safe_length(h: Tensor) -> Tensor:
    """Segment lengths with empty segments (h = 0: an empty ray, near == far) set to 1.

    Every use multiplies by an offset s ∈ [0, h], which is 0 there, so values are exact and
    neither values nor gradients become 0/0.
    """
    return torch.where(h > 0, h, torch.ones_like(h))


def spline_density(knots_t: Tensor, knots_sigma: Tensor, t: Tensor) -> Tensor:
    """σ ``[n_rays, m]`` of the spline at ``t`` ``[n_rays, m]`` (0 outside the knots)."""
    _check_spline(knots_t, knots_sigma)
    k, s, h = _spline_segment(knots_t, t)
    s_a, s_b = knots_sigma.gather(-1, k), knots_sigma.gather(-1, k + 1)
    value = s_a + (s_b - s_a) * s / _safe_length(h)
    inside = (t >= knots_t[:, :1]) & (t <= knots_t[:, -1:])
    return torch.where(inside, value, torch.zeros_like(value))


def spline_optical_depth(knots_t: Tensor, knots_sigma: Tensor, t: Tensor) -> Tensor:
    """Exact Λ(t) ``[n_rays, m]`` of the spline from its first knot (constant past the last).

    Example:
        >>> kt = torch.tensor([[0.0, 1.0, 2.0]]); ks = torch.tensor([[0.0, 2.0, 2.0]])
        >>> spline_optical_depth(kt, ks, torch.tensor([[0.5, 1.0, 2.0]]))
        tensor([[0.2500, 1.0000, 3.0000]])
    """
    lam_k = spline_knot_depth(knots_t, knots_sigma)
    k, s, h = _spline_segment(knots_t, t)
    s_a, s_b = knots_sigma.gather(-1, k), knots_sigma.gather(-1, k + 1)
    m = (s_b - s_a) / _safe_length(h)
    return lam_k.gather(-1, k) + s_a * s + 0.5 * m * s * s


def invert_spline(knots_t: Tensor, knots_sigma: Tensor, tau: Tensor) -> Tensor:
    """Closed-form t ``[n_rays, m]`` with Λ_spline(t) = τ (no gradient; generalised inverse).

    Args:
        knots_t: ``[n_rays, K]`` increasing knots; knots_sigma: ``[n_rays, K]`` ≥ 0.
        tau: ``[n_rays, m]`` targets in [0, Λ(last knot)] (clamped into it).

    Example:
        >>> kt = torch.tensor([[0.0, 1.0, 2.0]]); ks = torch.tensor([[0.0, 2.0, 2.0]])
        >>> invert_spline(kt, ks, torch.tensor([[0.25, 1.0, 3.0]]))
        tensor([[0.5000, 1.0000, 2.0000]])
    """
    _check_spline(knots_t, knots_sigma)
    if tau.ndim != 2 or tau.shape[0] != knots_t.shape[0]:
        raise ValueError(f"tau must be [n_rays={knots_t.shape[0]}, m], got {tuple(tau.shape)}")
    with torch.no_grad():
        knots_t, knots_sigma, tau = knots_t.detach(), knots_sigma.detach(), tau.detach()
        lam_k = spline_knot_depth(knots_t, knots_sigma)
        tau = torch.minimum(tau.clamp_min(0.0), lam_k[:, -1:])
        upper = lam_k[:, 1:].contiguous()
        k_pos = torch.searchsorted(upper, tau.contiguous(), right=False)  # first Λ_{k+1} ≥ τ
        k_zero = torch.searchsorted(upper, tau.contiguous(), right=True)  # first Λ_{k+1} > τ
        k = torch.where(tau > 0, k_pos, k_zero).clamp(0, knots_t.shape[-1] - 2)
        t_a = knots_t.gather(-1, k)
        h = knots_t.gather(-1, k + 1) - t_a
        s_a, s_b = knots_sigma.gather(-1, k), knots_sigma.gather(-1, k + 1)
        m = (s_b - s_a) / _safe_length(h)
        delta = (tau - lam_k.gather(-1, k)).clamp_min(0.0)
        disc = (s_a * s_a + 2.0 * m * delta).clamp_min(0.0)
        s = 2.0 * delta / (s_a + torch.sqrt(disc)).clamp_min(ROOT_DENOM_MIN)
        return t_a + torch.minimum(s, h)


__all__ = [
    "ROOT_DENOM_MIN",
    "invert_spline",
    "spline_density",
    "spline_knot_depth",
    "spline_optical_depth",
]
