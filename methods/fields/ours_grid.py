"""ours_grid: the seed's "spatial progressive upsampling" model, with exact optical depth.

Density ``σ(x) = trilinear(softplus(w))(x)`` — trilinear interpolation of softplus'd vertex
weights ``w`` — so σ ≥ 0 with no activation after interpolation, and along a ray σ is a cubic
inside each voxel: :mod:`methods.fields.grid_optical_depth` integrates it exactly (2-point
Gauss–Legendre per voxel crossing) for ``optical_depth`` and inverts it for
``invert_optical_depth``. Colour: a grid of features (interpolated raw) and a small MLP of the
features and, optionally, the SH basis of the view direction.

Progressive upsampling (``upsample_to`` at fractions ``upsample_at`` of training): the
softplus'd vertex values ``v = softplus(w)`` are resampled trilinearly, and the new raw weights
set to ``w' = softplus^{-1}(v')``. Resolutions must be *nested* (``R' - 1`` a multiple of
``R - 1`` on every axis, e.g. 8 → 15 → 29 or 16 → 31), so the old vertex planes are planes of the
new grid: the trilinear interpolant of ``v'`` equals that of ``v`` everywhere, hence σ is
unchanged (to float rounding of softplus^{-1}); the feature grid is resampled the same way (raw
features), so the colour is unchanged as well. Tested.

Optional pruning (``prune_at``): vertices with ``v < prune_threshold`` whose neighbourhood is
also below it are switched off (:class:`~methods.encodings.grid.VertexMask`); their voxels
report ``occupied = False`` and are never evaluated.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nvsbench.methods.encodings.grid import (
    VertexMask,
    as_resolution,
    channels_first,
    channels_last,
    corner_indices_weights,
    events_at,
    gather_interpolate,
    inside_unit_box,
    inverse_softplus,
    is_nested,
    schedule_steps,
    total_variation,
    upsample_grid,
    upsample_schedule,
)
from nvsbench.methods.encodings.sh import sh_basis, sh_dim
from nvsbench.methods.fields.base import Field
from nvsbench.methods.fields.grid_optical_depth import ExactGridOpticalDepth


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


def check_points(x: Tensor, name: str = "x") -> None:
    if x.shape[-1] != 3:
        raise ValueError(f"{name} must be [..., 3] points, got {tuple(x.shape)}")


class OursGrid(ExactGridOpticalDepth, Field):
    """Trilinear softplus-vertex density + feature grid + small colour MLP.

    Args:
        aabb: ``[2, 3]`` scene box (the harness passes it).
        resolution: initial vertices per axis (int or 3 ints).
        upsample_to: resolutions after each upsampling (nested, increasing).
        upsample_at: fractions of training at which each upsampling happens.
        feature_dim: colour features per vertex.
        view_degree: SH degree of the view direction fed to the MLP (None: view-independent).
        hidden, mlp_layers: colour MLP width and hidden layers.
        init_density: σ of every vertex at initialisation (world units⁻¹).
        init_feature_std: std of the random feature init.
        prune_at, prune_threshold: fractions of training at which vertices with σ below the
            threshold (and all neighbours below it) are switched off.
        tv_density, tv_features: weights of total-variation regularisers (0: off).
        lr_density, lr_features, lr_mlp: per-group learning rates (None: the harness lr).
    """

    def __init__(
        self,
        aabb=None,
        *,
        resolution=16,
        upsample_to=(31,),
        upsample_at=(0.3,),
        feature_dim: int = 8,
        view_degree: int | None = 1,
        hidden: int = 32,
        mlp_layers: int = 1,
        init_density: float = 0.1,
        init_feature_std: float = 0.1,
        prune_at=(),
        prune_threshold: float = 0.01,
        tv_density: float = 0.0,
        tv_features: float = 0.0,
        lr_density: float | None = None,
        lr_features: float | None = None,
        lr_mlp: float | None = None,
    ):
        super().__init__(aabb)
        res = as_resolution(resolution)
        self.upsample_to, self.upsample_at = upsample_schedule(upsample_to, upsample_at)
        chain = [res, *self.upsample_to]
        for old, new in zip(chain[:-1], chain[1:], strict=True):
            if not is_nested(old, new) or old == new:
                raise ValueError(
                    f"ours_grid upsampling {old} -> {new} is not nested: need R_new - 1 a "
                    "multiple of R_old - 1 on each axis (e.g. 8 -> 15, 16 -> 31) so the field is "
                    "unchanged by the upsampling"
                )
        self.prune_at = [float(f) for f in prune_at]
        self.prune_threshold = float(prune_threshold)
        if init_density <= 0:
            raise ValueError(f"init_density must be > 0 (softplus > 0), got {init_density}")
        raw0 = inverse_softplus(torch.tensor(float(init_density), dtype=torch.float64)).item()
        self.raw = nn.Parameter(torch.full((1, *res), raw0))
        # channels-last [Rx, Ry, Rz, F]: rows gather contiguously (see gather_interpolate)
        self.features = nn.Parameter(torch.randn(*res, feature_dim) * init_feature_std)
        self.mask = VertexMask(res)
        self.color = ColorMLP(feature_dim, view_degree, hidden, mlp_layers)
        self.tv_density, self.tv_features = float(tv_density), float(tv_features)
        self.lrs = {"density": lr_density, "features": lr_features, "mlp": lr_mlp}

    # ----------------------------------------------------------------------------- density
    @property
    def resolution(self) -> tuple[int, int, int]:
        return tuple(self.raw.shape[1:])

    def vertex_sigma(self) -> Tensor:
        """``[Rx, Ry, Rz]`` non-negative vertex densities (dead vertices 0)."""
        v = F.softplus(self.raw[0])
        return v if self.mask.all_on else v * self.mask.vertex.to(v.dtype)

    def _interp(self, x: Tensor, features: bool):
        """σ ``[n]`` (0 outside the box) and optionally features ``[n, F]`` at ``x`` ``[n, 3]``;
        one set of corner indices / weights serves both grids."""
        u = self.normalize(x)
        idx, w = corner_indices_weights(u, self.resolution)
        sigma = gather_interpolate(self.vertex_sigma().reshape(-1, 1), idx, w)[:, 0]
        sigma = sigma * inside_unit_box(u).to(sigma.dtype)
        if not features:
            return sigma, None
        feats = gather_interpolate(self.features.reshape(-1, self.features.shape[-1]), idx, w)
        return sigma, feats

    def density(self, x: Tensor) -> Tensor:
        """``x`` ``[..., 3]`` → σ ``[...]`` (0 outside the box)."""
        check_points(x)
        return self._interp(x.reshape(-1, 3), False)[0].reshape(x.shape[:-1])

    def forward(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        """``x, d`` ``[..., 3]`` → ``(σ [...], rgb [..., 3])``."""
        check_points(x)
        check_points(d, "d")
        sigma, feats = self._interp(x.reshape(-1, 3), True)
        rgb = self.color(feats, d.reshape(-1, 3))
        return sigma.reshape(x.shape[:-1]), rgb.reshape(*x.shape[:-1], 3)

    def occupied(self, x: Tensor) -> Tensor:
        """False outside the box and in voxels whose 8 vertices are pruned (σ ≡ 0 there)."""
        u = self.normalize(x)
        return inside_unit_box(u) if self.mask.all_on else self.mask.occupied(u)

    # ----------------------------------------------------------------------------- training
    def regularizer(self) -> Tensor | None:
        terms = []
        if self.tv_density > 0:
            terms.append(self.tv_density * total_variation(self.vertex_sigma()[None]))
        if self.tv_features > 0:
            terms.append(self.tv_features * total_variation(channels_first(self.features)))
        return sum(terms) if terms else None

    def param_groups(self, lr: float) -> list[dict]:
        def pick(key):
            return lr if self.lrs[key] is None else float(self.lrs[key])

        return [
            {"params": [self.raw], "lr": pick("density"), "name": "density"},
            {"params": [self.features], "lr": pick("features"), "name": "features"},
            {"params": list(self.color.parameters()), "lr": pick("mlp"), "name": "mlp"},
        ]

    def on_step(self, step: int, total_steps: int) -> bool:
        replaced = False
        for _ in events_at(step, total_steps, self.prune_at):
            self.prune()
        for i in events_at(step, total_steps, self.upsample_at):
            self.upsample(self.upsample_to[i])
            replaced = True
        return replaced

    def schedule(self, total_steps: int) -> dict:
        """The steps at which this field's events happen for a budget (for logs and tests)."""
        return {
            "upsample": schedule_steps(self.upsample_at, total_steps),
            "prune": schedule_steps(self.prune_at, total_steps),
        }

    @torch.no_grad()
    def prune(self) -> None:
        """Switch off vertices whose σ and all neighbours' σ are below ``prune_threshold``."""
        self.mask.prune(self.vertex_sigma(), self.prune_threshold)

    @torch.no_grad()
    def upsample(self, resolution) -> None:
        """Resample to ``resolution`` (nested) leaving σ and rgb unchanged everywhere."""
        res = as_resolution(resolution)
        if not is_nested(self.resolution, res):
            raise ValueError(f"upsampling {self.resolution} -> {res} is not nested")
        v = upsample_grid(self.vertex_sigma().double()[None], res)
        raw = inverse_softplus(v).to(self.raw.dtype)
        self.mask.upsample(res)
        self.raw = nn.Parameter(raw.contiguous())
        feats = upsample_grid(channels_first(self.features), res)
        self.features = nn.Parameter(channels_last(feats))


__all__ = ["ColorMLP", "OursGrid"]
