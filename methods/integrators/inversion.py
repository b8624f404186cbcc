"""Opacity inversion's gradient: levels to optical depths, and the implicit-function gradient.

Opacity O(t) = 1 - exp(-Λ(t)) is monotone, so O(t) = y is solved as Λ(t) = τ with
τ = -log(1 - y) (:func:`levels_to_tau`). The solvers live below the integrators, in
:mod:`methods.numerics` (the density spline's closed-form inverse, bisection) and in the fields
(their exact inverses); they carry no gradient. :func:`attach_ift_gradient` gives the solution
the implicit-function gradient ∂t/∂Φ = -(∂Λ(t; Φ)/∂Φ - ∂τ/∂Φ) / σ(t) through the construction
``t = t0 + (r - stopgrad(r))`` with ``r = -(Λ(t0; Φ) - τ(Φ)) · inv(σ(t0))``, whose value is t0
exactly. Where σ(t0) is ~0 (a sample on the edge of empty space, where the true derivative is
unbounded: a little density there moves the sample discontinuously) 1/σ is replaced by
σ / SIGMA_FLOOR² below SIGMA_FLOOR: exactly 1/σ for σ ≥ SIGMA_FLOOR (gradients there are the
true IFT ones), continuous, bounded by 1 / SIGMA_FLOOR, and 0 at σ = 0 (such a sample does not
move). Pure functions on tensors (docs/design.md §5).
"""

from __future__ import annotations

import torch
from torch import Tensor

# Density (1/length) below which the implicit-function gradient is damped: |∂t/∂Λ| ≤ 1/floor.
SIGMA_FLOOR = 1e-3


def levels_to_tau(frac: Tensor, lam_far: Tensor) -> Tensor:
    """Optical depth τ ``[n_rays, m]`` of the opacity level y = frac·O(t_far).

    Args:
        frac: ``[n_rays, m]`` levels as fractions of the ray's total opacity, in [0, 1].
        lam_far: ``[n_rays]`` optical depth of the whole ray (near to far).

    τ = -log(1 - frac·(1 - e^{-Λ_f})) = -log((1 - frac) + frac·e^{-Λ_f}): finite even where
    1 - e^{-Λ_f} rounds to 1. Where the log's argument underflows (below the smallest normal
    float: frac = 1 on a ray with Λ_f > ~87 in float32, reached by a field with one very dense
    stretch), τ is Λ_f, its exact value there: -log(0) = inf would make the implicit-function
    gradient inf - inf = NaN, and the log's backward 1/arg overflows to inf for a subnormal
    argument. Differentiable in ``lam_far`` (gradient 1 there).
    """
    if frac.ndim != 2 or lam_far.shape != frac.shape[:1]:
        raise ValueError(
            f"frac must be [n_rays, m] and lam_far [n_rays]; got {tuple(frac.shape)}, "
            f"{tuple(lam_far.shape)}"
        )
    arg = (1.0 - frac) + frac * torch.exp(-lam_far)[:, None]
    underflow = arg < torch.finfo(arg.dtype).tiny
    if not bool(underflow.any()):
        return -torch.log(arg)
    # 1 - frac >= machine epsilon / 2 whenever frac < 1, so arg is this small only at
    # frac == 1, where τ = Λ_f. The log gets 1 there, so that neither branch's backward sees
    # 1/arg.
    tau = -torch.log(torch.where(underflow, torch.ones_like(arg), arg))
    return torch.where(underflow, lam_far[:, None].expand_as(tau), tau)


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


__all__ = ["SIGMA_FLOOR", "attach_ift_gradient", "levels_to_tau", "regularised_inverse_density"]
