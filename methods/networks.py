"""MLP building blocks the fields compose: a ReLU trunk with skip connections and a colour
head on features and the encoded view direction."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nvsbench.methods.encodings.sh import sh_basis, sh_dim


class MLPTrunk(nn.Module):
    """ReLU MLP ``[n, in_dim] -> [n, width]`` whose input is concatenated again after the
    layers listed in ``skips`` (0-based: ``skips=(4,)`` with 8 layers is the paper's
    "concatenate the input to the fifth layer's activation").

    The skip layers' concatenation is never materialised: their weight is applied in two
    halves, accumulated in place.
    """

    def __init__(self, in_dim: int, n_layers: int, width: int, skips: Sequence[int] = ()):
        super().__init__()
        skips = tuple(int(s) for s in skips)
        if n_layers < 1 or width < 1:
            raise ValueError(f"MLPTrunk: need n_layers, width >= 1, got {n_layers}, {width}")
        if any(not 0 <= s < n_layers - 1 for s in skips):
            raise ValueError(
                f"MLPTrunk: skips {skips} must lie in [0, n_layers - 1 = {n_layers - 1})"
            )
        self.in_dim, self.n_layers, self.width, self.skips = in_dim, n_layers, width, skips
        layers = []
        for i in range(n_layers):
            fan_in = in_dim if i == 0 else width + (in_dim if (i - 1) in skips else 0)
            layers.append(nn.Linear(fan_in, width))
        self.layers = nn.ModuleList(layers)

    def forward(self, enc: Tensor) -> Tensor:
        h = F.relu(F.linear(enc, self.layers[0].weight, self.layers[0].bias), inplace=True)
        for i in range(1, self.n_layers):
            layer = self.layers[i]
            if (i - 1) in self.skips:
                # [h, enc] @ W^T = h @ W_h^T + enc @ W_x^T: two accumulating products instead
                # of a concatenated copy (and its split in the backward pass).
                w_h, w_x = layer.weight[:, : self.width], layer.weight[:, self.width :]
                h = torch.addmm(torch.addmm(layer.bias, enc, w_x.T), h, w_h.T)
            else:
                h = F.linear(h, layer.weight, layer.bias)
            h = F.relu(h, inplace=True)
        return h

    def forward_reference(self, enc: Tensor) -> Tensor:
        """Plain layer-by-layer evaluation with explicit concatenation."""
        h = enc
        for i, layer in enumerate(self.layers):
            h = F.relu(layer(h))
            if i in self.skips:
                h = torch.cat([h, enc], dim=-1)
        return h


class ColorMLP(nn.Module):
    """``rgb = sigmoid(MLP([features, SH_view_degree(d)]))``; ``view_degree=None``: no view
    input (Lambertian colour)."""

    def __init__(self, feature_dim: int, view_degree: int | None, hidden: int, layers: int):
        super().__init__()
        self.view_degree = view_degree
        in_dim = feature_dim + (0 if view_degree is None else sh_dim(view_degree))
        mods: list[nn.Module] = []
        for _ in range(layers):
            mods += [nn.Linear(in_dim, hidden), nn.ReLU(inplace=True)]
            in_dim = hidden
        mods.append(nn.Linear(in_dim, 3))
        self.net = nn.Sequential(*mods)

    def forward(self, features: Tensor, d: Tensor) -> Tensor:
        """``features`` ``[n, F]``, ``d`` ``[n, 3]`` unit → rgb ``[n, 3]`` in (0, 1)."""
        if self.view_degree is not None:
            features = torch.cat([features, sh_basis(d, self.view_degree)], dim=-1)
        return torch.sigmoid(self.net(features))


__all__ = ["ColorMLP", "MLPTrunk"]
