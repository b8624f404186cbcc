"""Activations shared by the fields: density activations by name, truncated exp, inverse
softplus."""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor

# Values of softplus below this are clamped before inverting: softplus^{-1}(y) = log(expm1(y))
# diverges as y -> 0 and float32 softplus never returns exactly 0 for finite inputs anyway.
SOFTPLUS_INV_MIN = 1e-30
# Above this softplus(x) == x to float64 precision (log1p(exp(-x)) < 1e-16), so the inverse is
# the identity; avoids expm1 overflow.
SOFTPLUS_LINEAR_ABOVE = 40.0


def inverse_softplus(y: Tensor) -> Tensor:
    """``softplus^{-1}(y) = log(expm1(y))`` for ``y > 0`` (clamped at :data:`SOFTPLUS_INV_MIN`)."""
    y = y.clamp_min(SOFTPLUS_INV_MIN)
    small = y < SOFTPLUS_LINEAR_ABOVE
    return torch.where(small, torch.log(torch.expm1(torch.where(small, y, torch.ones_like(y)))), y)


# trunc_exp (Instant-NGP / torch-ngp): exp in the forward pass, exp of the clamped input in the
# backward pass, so one large pre-activation cannot blow up a gradient step.
TRUNC_EXP_GRAD_CLAMP = 15.0


class _TruncExp(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        ctx.save_for_backward(x)
        return torch.exp(x)

    @staticmethod
    def backward(ctx, g):
        (x,) = ctx.saved_tensors
        return g * torch.exp(x.clamp(max=TRUNC_EXP_GRAD_CLAMP))


def trunc_exp(x: Tensor) -> Tensor:
    """exp(x) whose gradient uses exp(min(x, TRUNC_EXP_GRAD_CLAMP))."""
    return _TruncExp.apply(x)


def _square(x: Tensor) -> Tensor:
    return x * x


DENSITY_ACTIVATIONS: dict[str, Callable[[Tensor], Tensor]] = {
    "relu": F.relu,
    "softplus": F.softplus,
    "square": _square,
    "trunc_exp": trunc_exp,
    "exp": torch.exp,
}


def get_density_activation(name: str) -> Callable[[Tensor], Tensor]:
    try:
        return DENSITY_ACTIVATIONS[name]
    except KeyError:
        raise ValueError(
            f"unknown density_activation {name!r}; choices: {sorted(DENSITY_ACTIVATIONS)}"
        ) from None


__all__ = [
    "DENSITY_ACTIVATIONS",
    "SOFTPLUS_INV_MIN",
    "SOFTPLUS_LINEAR_ABOVE",
    "TRUNC_EXP_GRAD_CLAMP",
    "get_density_activation",
    "inverse_softplus",
    "trunc_exp",
]
