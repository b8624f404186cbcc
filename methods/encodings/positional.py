"""NeRF's positional encoding γ(x) = [x, sin(2^k x), cos(2^k x)]_{k < L}.

Frequencies are ``2^k`` for ``k = 0 .. L-1`` without a factor π, as in the NeRF reference code;
fields feed it points normalised to [-1, 1]^3 of their box, so the lowest band has a period of
2π (longer than the box: no aliasing of the box onto itself) and the highest ``2π / 2^(L-1)``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

HALF_PI = 0.5 * math.pi  # cos(y) = sin(y + π/2): one sin call evaluates both halves


class PositionalEncoding(nn.Module):
    """``[..., in_dim] -> [..., out_dim]`` with ``out_dim = in_dim · (2 L + include_input)``.

    Layout of the output: ``[x (if include_input), sin(2^0 x), ..., sin(2^{L-1} x),
    cos(2^0 x), ..., cos(2^{L-1} x)]``, each block ``in_dim`` wide (the order is irrelevant to a
    following linear layer; this one needs a single ``sin`` over a contiguous buffer).

    Args:
        in_dim: input coordinates (3 for points and directions).
        n_frequencies: ``L``; 0 gives the identity (with ``include_input``).
        include_input: prepend the raw input.
    """

    def __init__(self, in_dim: int = 3, n_frequencies: int = 10, include_input: bool = True):
        super().__init__()
        if in_dim < 1 or n_frequencies < 0:
            raise ValueError(
                f"PositionalEncoding: need in_dim >= 1 and n_frequencies >= 0, "
                f"got {in_dim}, {n_frequencies}"
            )
        if n_frequencies == 0 and not include_input:
            raise ValueError("PositionalEncoding: n_frequencies=0 without the input is empty")
        self.in_dim = in_dim
        self.n_frequencies = n_frequencies
        self.include_input = include_input
        self.out_dim = in_dim * (2 * n_frequencies + int(include_input))
        freqs = 2.0 ** torch.arange(n_frequencies, dtype=torch.float32)
        # [2L] scales (powers of two: exact in any dtype); the last L rows get +π/2 -> cos.
        self.register_buffer("_scales", torch.cat([freqs, freqs]), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        if x.shape[-1] != self.in_dim:
            raise ValueError(
                f"PositionalEncoding: x must be [..., {self.in_dim}], got {tuple(x.shape)}"
            )
        if self.n_frequencies == 0:
            return x
        scales = self._scales.to(x.dtype)
        # [..., 2L, in_dim] -> sin in place -> flatten to [..., 2L·in_dim]. The π/2 is added as
        # a Python float so it is rounded in x's own precision.
        arg = x[..., None, :] * scales[:, None]
        arg[..., self.n_frequencies :, :] += HALF_PI
        # In place only when no gradient flows to x (sin's backward needs its input).
        enc = (arg.sin() if arg.requires_grad else arg.sin_()).flatten(-2)
        if self.include_input:
            return torch.cat([x, enc], dim=-1)
        return enc

    def extra_repr(self) -> str:
        return (
            f"in_dim={self.in_dim}, n_frequencies={self.n_frequencies}, "
            f"include_input={self.include_input}, out_dim={self.out_dim}"
        )


def positional_encoding_reference(x: Tensor, n_frequencies: int, include_input: bool) -> Tensor:
    """The slow, obviously correct form (a loop over bands) the fast path is tested against."""
    parts = [x] if include_input else []
    parts += [torch.sin(2.0**k * x) for k in range(n_frequencies)]
    parts += [torch.cos(2.0**k * x) for k in range(n_frequencies)]
    return torch.cat(parts, dim=-1)


__all__ = ["PositionalEncoding", "positional_encoding_reference"]
