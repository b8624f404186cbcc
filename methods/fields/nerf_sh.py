"""NeRF-SH (Yu et al., PlenOctrees 2021): the MLP sees only the point and outputs density and
spherical-harmonic coefficients per colour channel; colour = sigmoid(Σ_lm k_lm Y_lm(d)).

The view direction enters only through the SH basis, so a field can be baked into a grid of
coefficients (the PlenOctree / Plenoxels representation).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from nvsbench.methods.encodings.positional import PositionalEncoding
from nvsbench.methods.encodings.sh import sh_basis, sh_dim
from nvsbench.methods.fields.base import Field, flat_points
from nvsbench.methods.networks import MLPTrunk
from nvsbench.methods.numerics.activations import get_density_activation

N_COLOR_CHANNELS = 3


class NeRFSH(Field):
    """σ(x) = act(MLP(γ(x))_0), rgb(x, d) = sigmoid(K(x) · Y(d)), K ``[3, (degree+1)²]``.

    Args:
        aabb: ``[2, 3]`` scene box.
        n_layers, width, skips, pos_frequencies: the trunk, as :class:`~methods.fields.nerf.NeRF`.
        sh_degree: 0..3 (PlenOctrees uses 3 in the paper; 2 is the quick default).
        density_activation, density_bias: as NeRF.
    """

    def __init__(
        self,
        aabb=None,
        *,
        n_layers: int = 4,
        width: int = 128,
        skips: Sequence[int] = (2,),
        pos_frequencies: int = 10,
        sh_degree: int = 2,
        density_activation: str = "relu",
        density_bias: float = 0.0,
        include_input: bool = True,
    ):
        super().__init__(aabb)
        self.sh_degree = sh_degree
        self.n_basis = sh_dim(sh_degree)
        self.pos_enc = PositionalEncoding(3, pos_frequencies, include_input)
        self.trunk = MLPTrunk(self.pos_enc.out_dim, n_layers, width, skips)
        # One head: column 0 is raw density, the rest the [3, n_basis] SH coefficients.
        self.head = nn.Linear(width, 1 + N_COLOR_CHANNELS * self.n_basis)
        self.density_activation_name = density_activation
        self._act = get_density_activation(density_activation)
        self.density_bias = float(density_bias)

    def _raw(self, x: Tensor) -> Tensor:
        return self.head(self.trunk(self.pos_enc(2.0 * self.normalize(x) - 1.0)))

    def _sigma(self, raw: Tensor) -> Tensor:
        return self._act(raw + self.density_bias) if self.density_bias else self._act(raw)

    def density(self, x: Tensor) -> Tensor:
        """``x`` ``[..., 3]`` -> σ ``[...]``."""
        shape = x.shape[:-1]
        h = self.trunk(
            self.pos_enc(2.0 * self.normalize(flat_points(x, "NeRFSH.density: x")) - 1.0)
        )
        raw = h @ self.head.weight[:1].T + self.head.bias[:1]  # only the density column
        return self._sigma(raw[:, 0]).reshape(shape)

    def sh_coefficients(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """``x`` ``[..., 3]`` -> (raw density ``[...]``, coefficients ``[..., 3, n_basis]``)."""
        shape = x.shape[:-1]
        raw = self._raw(flat_points(x, "NeRFSH: x"))
        coeffs = raw[:, 1:].reshape(*shape, N_COLOR_CHANNELS, self.n_basis)
        return raw[:, 0].reshape(shape), coeffs

    def forward(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        """``x``, ``d`` ``[..., 3]`` -> (σ ``[...]``, rgb ``[..., 3]``)."""
        if d.shape != x.shape:
            raise ValueError(f"NeRFSH: d {tuple(d.shape)} must match x {tuple(x.shape)}")
        shape = x.shape[:-1]
        raw = self._raw(flat_points(x, "NeRFSH: x"))
        basis = sh_basis(d.reshape(-1, 3), self.sh_degree)  # [n, n_basis]
        coeffs = raw[:, 1:].view(-1, N_COLOR_CHANNELS, self.n_basis)
        # Broadcast multiply + sum: faster on CPU than a batch of [3, n_basis] x [n_basis] bmm.
        rgb = torch.sigmoid((coeffs * basis[:, None, :]).sum(-1))
        return self._sigma(raw[:, 0]).reshape(shape), rgb.reshape(*shape, N_COLOR_CHANNELS)


__all__ = ["NeRFSH"]
