"""Opacity inversion: find t with Λ(t) = τ, and give t the implicit-function gradient.

Pure functions on tensors (DESIGN §5). Opacity O(t) = 1 - exp(-Λ(t)) is monotone, so O(t) = y is
solved as Λ(t) = τ with τ = -log(1 - y). Two solvers:

* :func:`invert_bisection` — any monotone Λ given as a callable (a field's exact
  ``optical_depth``): vectorised bisection with a fixed iteration count from a named tolerance,
  then one secant step inside the final bracket;
* :func:`invert_spline` — closed form for a piecewise-linear density spline, whose Λ is piecewise
  quadratic: the per-segment quadratic is solved with the cancellation-free root
  s = 2Δ / (σ_a + sqrt(σ_a² + 2 m Δ)), which degrades gracefully to the linear Δ/σ_a as the
  slope m → 0 (no separate branch needed).

Both return the *generalised inverse* that the estimators want on flat stretches of O (empty
space): for τ > 0 the first t with Λ(t) ≥ τ; for τ = 0 the first t where Λ starts to rise (the
limit y → 0+), so an opacity level 0 lands where matter begins, not at the near plane.

Solvers carry no gradient. :func:`attach_ift_gradient` gives the solution the implicit-function
gradient ∂t/∂Φ = -(∂Λ(t; Φ)/∂Φ - ∂τ/∂Φ) / σ(t) through the construction
``t = t0 + (r - stopgrad(r))`` with ``r = -(Λ(t0; Φ) - τ(Φ)) · inv(σ(t0))``, whose value is t0
exactly. Where σ(t0) is ~0 (a sample on the edge of empty space, where the true derivative is
unbounded: a little density there moves the sample discontinuously) 1/σ is replaced by
σ / SIGMA_FLOOR² below SIGMA_FLOOR: exactly 1/σ for σ ≥ SIGMA_FLOOR (gradients there are the
true IFT ones), continuous, bounded by 1 / SIGMA_FLOOR, and 0 at σ = 0 (such a sample does not
move).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

# Bisection stops once the bracket is below this width (in units of t; absolute). With the secant
# step after it the solution is far more accurate than the bracket; 1e-9 keeps O(O^{-1}(y)) = y
# to ~1e-9·σ_max·T in float64 and costs ~32 iterations on a span of 4.
BISECTION_TOL = 1e-9
# The bisection tolerance is raised to this many ulps of |t| of the working dtype (float32: no
# point in iterating below ~1e-6 at t ~ 4; float64 keeps BISECTION_TOL).
DTYPE_ULPS = 4.0
# Density (1/length) below which the implicit-function gradient is damped: |∂t/∂Λ| ≤ 1/floor.
SIGMA_FLOOR = 1e-3
# Denominator guard of the stable quadratic root: only reached when σ_a = 0 and m·Δ = 0, i.e. a
# flat empty segment with Δ = 0, whose root is s = 0 whatever the guard.
ROOT_DENOM_MIN = 1e-30


def bisection_iterations(span: float, tol: float = BISECTION_TOL) -> int:
    """Iterations for a bracket of width ``span`` to shrink below ``tol``."""
    return max(1, math.ceil(math.log2(max(span, tol) / tol)))


def levels_to_tau(frac: Tensor, lam_far: Tensor) -> Tensor:
    """Optical depth τ ``[n_rays, m]`` of the opacity level y = frac·O(t_far).

    Args:
        frac: ``[n_rays, m]`` levels as fractions of the ray's total opacity, in [0, 1].
        lam_far: ``[n_rays]`` optical depth of the whole ray (near to far).

    τ = -log(1 - frac·(1 - e^{-Λ_f})) = -log((1 - frac) + frac·e^{-Λ_f}): finite even where
    1 - e^{-Λ_f} rounds to 1 (frac = 1 gives exactly Λ_f). Differentiable in ``lam_far``.
    """
    if frac.ndim != 2 or lam_far.shape != frac.shape[:1]:
        raise ValueError(
            f"frac must be [n_rays, m] and lam_far [n_rays]; got {tuple(frac.shape)}, "
            f"{tuple(lam_far.shape)}"
        )
    return -torch.log((1.0 - frac) + frac * torch.exp(-lam_far)[:, None])


def invert_bisection(
    optical_depth: Callable[[Tensor], Tensor],
    tau: Tensor,
    lo: Tensor,
    hi: Tensor,
    *,
    tol: float = BISECTION_TOL,
) -> tuple[Tensor, int]:
    """Solve Λ(t) = τ for t in [lo, hi] by bisection (no gradient).

    Args:
        optical_depth: callable ``t [n_rays, m] -> Λ [n_rays, m]``, non-decreasing in t,
            with Λ(lo) = 0 (pass Λ relative to the near plane).
        tau: ``[n_rays, m]`` targets ≥ 0.
        lo, hi: ``[n_rays]`` bracket.
        tol: bracket width at which to stop (raised to DTYPE_ULPS ulps of |t| of the dtype);
            the iteration count is fixed from it.

    Returns:
        ``(t [n_rays, m], n_calls)``: the generalised inverse (module docstring) and how many
        times ``optical_depth`` was called on the ``[n_rays, m]`` grid.

    Example:
        >>> f = lambda t: 2.0 * t          # σ = 2 on [0, 1]
        >>> t, _ = invert_bisection(f, torch.tensor([[0.5, 1.0]]), torch.zeros(1), torch.ones(1))
        >>> t
        tensor([[0.2500, 0.5000]])
    """
    if tau.ndim != 2 or lo.shape != tau.shape[:1] or hi.shape != lo.shape:
        raise ValueError(
            f"tau must be [n_rays, m], lo/hi [n_rays]; got {tuple(tau.shape)}, "
            f"{tuple(lo.shape)}, {tuple(hi.shape)}"
        )
    with torch.no_grad():
        tau = tau.detach()
        a = lo.detach()[:, None].expand_as(tau).clone()
        b = hi.detach()[:, None].expand_as(tau).clone()
        lam_a = torch.zeros_like(tau)
        lam_b = optical_depth(b).detach()
        span = float((hi - lo).max()) if lo.numel() else 0.0
        # No bracket narrower than the dtype resolves at these t is worth iterating for.
        t_abs = float(torch.maximum(lo.abs(), hi.abs()).max()) if lo.numel() else 0.0
        tol = max(tol, DTYPE_ULPS * torch.finfo(tau.dtype).eps * t_abs)
        n_iter = bisection_iterations(span, tol)
        for _ in range(n_iter):
            mid = 0.5 * (a + b)
            lam = optical_depth(mid).detach()
            # Move the lower end while Λ is below the target, or still exactly zero (so that
            # τ = 0 finds where Λ starts to rise).
            go_right = (lam < tau) | (lam <= 0)
            a = torch.where(go_right, mid, a)
            lam_a = torch.where(go_right, lam, lam_a)
            b = torch.where(go_right, b, mid)
            lam_b = torch.where(go_right, lam_b, lam)
        # Secant step inside the final bracket (Λ is smooth there unless at a kink).
        denom = lam_b - lam_a
        w = torch.where(
            denom > 0,
            (tau - lam_a) / denom.clamp_min(torch.finfo(tau.dtype).tiny),
            torch.ones_like(tau),
        )
        t = a + (b - a) * w.clamp(0.0, 1.0)
    return t, n_iter + 1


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


def regularised_inverse_density(sigma: Tensor, floor: float = SIGMA_FLOOR) -> Tensor:
    """1/σ where σ ≥ floor, σ/floor² below it: bounded by 1/floor, 0 at σ = 0, continuous.

    Example:
        >>> s = torch.tensor([0.0, 0.5e-3, 1e-3, 2.0], dtype=torch.float64)
        >>> [round(v, 9) for v in regularised_inverse_density(s).tolist()]
        [0.0, 500.0, 1000.0, 0.5]
    """
    return torch.where(sigma >= floor, 1.0 / sigma.clamp_min(floor), sigma / (floor * floor))


def attach_ift_gradient(
    t0: Tensor, lam_at_t0: Tensor, tau: Tensor, sigma_at_t0: Tensor, floor: float = SIGMA_FLOOR
) -> Tensor:
    """Return t0 (same value) carrying ∂t/∂Φ = -(∂Λ(t0; Φ)/∂Φ - ∂τ/∂Φ) / σ(t0).

    Args:
        t0: ``[n_rays, m]`` solutions of Λ(t) = τ (detached or not; detached here).
        lam_at_t0: ``[n_rays, m]`` Λ(t0; Φ) evaluated at the detached t0, with graph to Φ.
        tau: ``[n_rays, m]`` the targets τ(Φ), with graph to Φ (e.g. through y_max).
        sigma_at_t0: ``[n_rays, m]`` σ(t0) (detached here).

    Example:
        >>> s = torch.tensor(2.0, requires_grad=True)         # Λ(t) = s·t, τ = 1 → t = 1/s
        >>> t = attach_ift_gradient(torch.tensor([[0.5]]), s * 0.5 * torch.ones(1, 1),
        ...                         torch.ones(1, 1), torch.full((1, 1), 2.0))
        >>> torch.autograd.grad(t.sum(), s)[0]                # d(1/s)/ds = -1/4
        tensor(-0.2500)
    """
    if not (t0.shape == lam_at_t0.shape == tau.shape == sigma_at_t0.shape):
        raise ValueError(
            f"t0 {tuple(t0.shape)}, lam_at_t0 {tuple(lam_at_t0.shape)}, tau {tuple(tau.shape)}, "
            f"sigma_at_t0 {tuple(sigma_at_t0.shape)} must match"
        )
    inv = regularised_inverse_density(sigma_at_t0.detach(), floor)
    r = -(lam_at_t0 - tau) * inv
    return t0.detach() + (r - r.detach())


__all__ = [
    "BISECTION_TOL",
    "DTYPE_ULPS",
    "SIGMA_FLOOR",
    "ROOT_DENOM_MIN",
    "bisection_iterations",
    "levels_to_tau",
    "invert_bisection",
    "spline_knot_depth",
    "spline_density",
    "spline_optical_depth",
    "invert_spline",
    "regularised_inverse_density",
    "attach_ift_gradient",
]
