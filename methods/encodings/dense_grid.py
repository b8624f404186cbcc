"""A learnable dense vertex grid with an activation before or after interpolation.

Two interpolation orders (docs/design.md §6):
    * *interpolate-then-activate* ``act(trilinear(raw))`` (DVGO's "post-activation"): sharp
      surfaces inside a voxel;
    * *activate-then-interpolate* ``trilinear(act(raw))``: with a non-negative activation the
      density is a trilinear polynomial of non-negative vertex values, a cubic along any ray
      inside a voxel, whose optical depth is integrated exactly by
      :mod:`methods.fields.grid_optical_depth`.

The building block for a new grid field; the shipped grid fields store their grids
channels-last and interpolate with :func:`~methods.numerics.interpolation.gather_interpolate`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nvsbench.methods.numerics.activations import inverse_softplus
from nvsbench.methods.numerics.interpolation import as_resolution, trilinear, upsample_grid


class DenseGrid(nn.Module):
    """A learnable dense grid with an optional activation before or after interpolation.

    Args:
        channels: values per vertex ``C``.
        resolution: vertices per axis (int or 3 ints).
        init: constant initial raw value, or ``None`` for N(0, ``init_std``²).
        init_std: std of the random init when ``init`` is None.
        activation: ``None``, ``"softplus"``, ``"relu"``, ``"sigmoid"`` or ``"exp"``.
        activate_vertices: True → ``trilinear(act(raw))``; False → ``act(trilinear(raw))``.
        impl: trilinear implementation (see :func:`trilinear`).
    """

    ACTIVATIONS = {
        None: lambda x: x,
        "softplus": F.softplus,
        "relu": F.relu,
        "sigmoid": torch.sigmoid,
        "exp": torch.exp,
    }

    def __init__(
        self,
        channels: int,
        resolution,
        *,
        init: float | None = 0.0,
        init_std: float = 0.1,
        activation: str | None = None,
        activate_vertices: bool = False,
        impl: str = "auto",
    ):
        super().__init__()
        if activation not in self.ACTIVATIONS:
            raise ValueError(
                f"activation must be one of {list(self.ACTIVATIONS)}, got {activation!r}"
            )
        res = as_resolution(resolution)
        if init is None:
            values = torch.randn(channels, *res) * init_std
        else:
            values = torch.full((channels, *res), float(init))
        self.grid = nn.Parameter(values)
        self.activation = activation
        self.activate_vertices = activate_vertices
        self.impl = impl

    @property
    def resolution(self) -> tuple[int, int, int]:
        return tuple(self.grid.shape[1:])

    def vertex_values(self) -> Tensor:
        """``[C, Rx, Ry, Rz]`` the values that are interpolated."""
        act = self.ACTIVATIONS[self.activation]
        return act(self.grid) if self.activate_vertices else self.grid

    def forward(self, u: Tensor) -> Tensor:
        """``u`` ``[..., 3]`` normalised points → ``[..., C]``."""
        out = trilinear(self.vertex_values(), u, self.impl)
        if self.activate_vertices:
            return out
        return self.ACTIVATIONS[self.activation](out)

    @torch.no_grad()
    def upsample(self, resolution) -> None:
        """Replace the grid by its trilinear resampling at ``resolution`` (a new Parameter).

        Interpolate-then-activate grids resample the raw values, which preserves the raw field
        exactly when :func:`is_nested`, hence the activated field too. Activate-then-interpolate
        grids resample the activated values and store their activation inverse (only softplus
        is invertible here), so the interpolated field is preserved to float tolerance.
        """
        if self.activate_vertices and self.activation not in (None, "softplus"):
            raise ValueError(
                f"upsampling activate-then-interpolate grids needs an invertible activation, "
                f"got {self.activation!r}"
            )
        if self.activate_vertices and self.activation == "softplus":
            new = inverse_softplus(upsample_grid(F.softplus(self.grid.double()), resolution))
            new = new.to(self.grid.dtype)
        else:
            new = upsample_grid(self.grid, resolution)
        self.grid = nn.Parameter(new.contiguous())


__all__ = ["DenseGrid"]
