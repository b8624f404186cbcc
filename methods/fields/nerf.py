"""NeRF's field (Mildenhall et al. 2020): positional encoding, an MLP with a skip connection, a
density head and a view-dependent colour head.

Points are normalised to [-1, 1]^3 of the field's box (``2 · Field.normalize(x) - 1``) before
encoding; directions are encoded as they are (unit vectors).

Speed (CPU-first): skip layers apply their weight in two halves accumulated by ``addmm``
(no concatenated copy); the colour branch's feature layer is linear (as in the paper), so
``W_c1 · (W_f h + b_f) = (W_c1 W_f) h + W_c1 b_f`` — the same function and the same parameters,
with one ``W × W`` product per point fewer (``W_c1 W_f`` is formed once per call).
``fold_feature_layer=False`` evaluates the unfolded network (the reference, tested equal).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nvsbench.methods.encodings.positional import PositionalEncoding
from nvsbench.methods.fields.base import Field, flat_points
from nvsbench.methods.networks import MLPTrunk
from nvsbench.methods.numerics.activations import get_density_activation


class NeRF(Field):
    """σ(x) = act(MLP(γ(x))) and rgb(x, d) = sigmoid(MLP_c([feature(x), γ(d)])).

    Args:
        aabb: ``[2, 3]`` scene box (points are normalised by it).
        n_layers, width, skips: the trunk (paper: 8, 256, (4,)).
        pos_frequencies, dir_frequencies: positional-encoding bands L for x and d.
        color_width: hidden width of the view-dependent colour layer (paper: width / 2).
        density_activation: one of :data:`DENSITY_ACTIVATIONS`.
        density_bias: added to the raw density before the activation (e.g. negative with
            softplus / exp to start near-empty).
        fold_feature_layer: evaluate the linear feature layer folded into the colour layer
            (same function; see module docstring).
    """

    def __init__(
        self,
        aabb=None,
        *,
        n_layers: int = 4,
        width: int = 128,
        skips: Sequence[int] = (2,),
        pos_frequencies: int = 10,
        dir_frequencies: int = 4,
        color_width: int = 64,
        density_activation: str = "relu",
        density_bias: float = 0.0,
        include_input: bool = True,
        fold_feature_layer: bool = True,
    ):
        super().__init__(aabb)
        self.pos_enc = PositionalEncoding(3, pos_frequencies, include_input)
        self.dir_enc = PositionalEncoding(3, dir_frequencies, include_input)
        self.trunk = MLPTrunk(self.pos_enc.out_dim, n_layers, width, skips)
        self.density_head = nn.Linear(width, 1)
        self.feature = nn.Linear(width, width)
        self.color_hidden = nn.Linear(width + self.dir_enc.out_dim, color_width)
        self.color_out = nn.Linear(color_width, 3)
        self.density_activation_name = density_activation
        self._act = get_density_activation(density_activation)
        self.density_bias = float(density_bias)
        self.fold_feature_layer = fold_feature_layer
        self.width = width

    def _trunk(self, x: Tensor) -> Tensor:
        return self.trunk(self.pos_enc(2.0 * self.normalize(x) - 1.0))

    def _sigma(self, raw: Tensor) -> Tensor:
        return self._act(raw + self.density_bias) if self.density_bias else self._act(raw)

    def density(self, x: Tensor) -> Tensor:
        """``x`` ``[..., 3]`` -> σ ``[...]``."""
        shape = x.shape[:-1]
        h = self._trunk(flat_points(x, "NeRF.density: x"))
        return self._sigma(self.density_head(h)[:, 0]).reshape(shape)

    def forward(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        """``x``, ``d`` ``[..., 3]`` -> (σ ``[...]``, rgb ``[..., 3]``)."""
        shape = x.shape[:-1]
        if d.shape != x.shape:
            raise ValueError(f"NeRF: d {tuple(d.shape)} must match x {tuple(x.shape)}")
        h = self._trunk(flat_points(x, "NeRF: x"))
        enc_d = self.dir_enc(d.reshape(-1, 3))
        if self.fold_feature_layer:
            sigma_raw, hidden = self._heads_folded(h, enc_d)
        else:
            sigma_raw, hidden = self._heads_reference(h, enc_d)
        rgb = torch.sigmoid(self.color_out(F.relu(hidden, inplace=True)))
        return self._sigma(sigma_raw).reshape(shape), rgb.reshape(*shape, 3)

    def _heads_folded(self, h: Tensor, enc_d: Tensor) -> tuple[Tensor, Tensor]:
        w_c = self.color_hidden.weight
        w_feat, w_dir = w_c[:, : self.width], w_c[:, self.width :]
        sigma_raw = torch.mv(h, self.density_head.weight[0]) + self.density_head.bias
        b = torch.addmv(self.color_hidden.bias, w_feat, self.feature.bias)
        hidden = torch.addmm(torch.addmm(b, enc_d, w_dir.T), h, (w_feat @ self.feature.weight).T)
        return sigma_raw, hidden

    def _heads_reference(self, h: Tensor, enc_d: Tensor) -> tuple[Tensor, Tensor]:
        feat = self.feature(h)
        return self.density_head(h)[:, 0], self.color_hidden(torch.cat([feat, enc_d], -1))


__all__ = ["NeRF"]
