"""ours_grid: the seed's "spatial progressive upsampling" model, with exact optical depth.

Density ``σ(x) = trilinear(softplus(w))(x)`` — trilinear interpolation of softplus'd vertex
weights ``w`` — so σ ≥ 0 with no activation after interpolation, and along a ray σ is a cubic
inside each voxel: :mod:`methods.fields.grid_optical_depth` integrates it exactly (each
voxel crossing's cubic in closed form) for ``optical_depth`` and inverts it for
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
also below it are switched off (:class:`~methods.encodings.vertex_mask.VertexMask`); their voxels
report ``occupied = False`` and are never evaluated.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nvsbench.methods.encodings.total_variation import total_variation
from nvsbench.methods.encodings.vertex_mask import VertexMask
from nvsbench.methods.fields.grid_base import GridField
from nvsbench.methods.fields.grid_optical_depth import ExactGridOpticalDepth
from nvsbench.methods.fields.schedule import schedule_steps, upsample_schedule
from nvsbench.methods.networks import ColorMLP
from nvsbench.methods.numerics.activations import inverse_softplus
from nvsbench.methods.numerics.interpolation import (
    as_resolution,
    channels_first,
    channels_last,
    gather_interpolate,
    inside_unit_box,
    is_nested,
    upsample_grid,
)


class OursGrid(ExactGridOpticalDepth, GridField):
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
        return self.mask.masked(F.softplus(self.raw[0]))

    def evaluate(self, x: Tensor, d: Tensor | None):
        """σ ``[n]`` (0 outside the box) and, with ``d``, rgb ``[n, 3]`` at ``x`` ``[n, 3]``;
        one set of corner indices / weights serves both grids."""
        u, idx, w = self.corners(x)
        sigma = self.interpolate_vertex_sigma(u, idx, w)
        if d is None:
            return sigma, None
        feats = gather_interpolate(self.features.reshape(-1, self.features.shape[-1]), idx, w)
        return sigma, self.color(feats, d)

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
        return [
            {"params": [self.raw], "lr": self.group_lr(lr, "density"), "name": "density"},
            {"params": [self.features], "lr": self.group_lr(lr, "features"), "name": "features"},
            {
                "params": list(self.color.parameters()),
                "lr": self.group_lr(lr, "mlp"),
                "name": "mlp",
            },
        ]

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


__all__ = ["OursGrid"]
