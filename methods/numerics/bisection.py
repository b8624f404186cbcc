"""Bisection for a monotone optical depth: the t with Λ(t) = τ for any Λ given as a callable.

Vectorised bisection with a fixed iteration count from a named tolerance, then one secant step
inside the final bracket. It returns the *generalised inverse* (see
:mod:`methods.numerics.spline`): for τ = 0 the first t where Λ starts to rise. No gradient.
Pure numerics (docs/design.md §5): the default inverse of an exact optical depth that has no
closed-form one.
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


def bisection_iterations(span: float, tol: float = BISECTION_TOL) -> int:
    """Iterations for a bracket of width ``span`` to shrink below ``tol``."""
    return max(1, math.ceil(math.log2(max(span, tol) / tol)))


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


__all__ = ["BISECTION_TOL", "DTYPE_ULPS", "bisection_iterations", "invert_bisection"]
