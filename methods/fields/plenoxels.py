"""Plenoxels (Fridovich-Keil, Yu et al., CVPR 2022): a sparse grid of density and SH
coefficients, trilinear interpolation, no network.

* Density: vertex values clamped ≥ 0 *before* interpolation, ``σ = trilinear(relu(s) · M)``
  (M: the live-vertex mask). svox2 clamps after interpolating; clamping first keeps σ a
  trilinear polynomial of non-negative vertex values, so the optical depth is exact
  (:mod:`methods.fields.grid_optical_depth`, shared with ours_grid). Differences from the
  paper: colour is ``sigmoid(Σ k_l^m Y_l^m(d))`` instead of ``relu(Σ + 0.5)``, and training
  uses the harness's Adam with per-tensor learning rates instead of RMSProp.
* Sparsity: a dense tensor plus a :class:`~methods.encodings.vertex_mask.VertexMask`. Pruned
  vertices are 0; a voxel with no live corner has σ ≡ 0 and ``occupied`` is False there, so
  integrators never evaluate it (empty space is really skipped).
* Pruning (``prune_at`` fractions): vertices with ``relu(s) < prune_threshold`` whose
  neighbours (``prune_dilation`` voxels) are also below it are switched off.
* Coarse-to-fine (``upsample_to`` at ``upsample_at``): the non-negative vertex densities
  ``relu(s) · M`` and the raw SH coefficients are resampled trilinearly and the mask grown to
  every vertex whose value can be non-zero. What is preserved: with nested resolutions
  (``R' - 1`` a multiple of ``R - 1``) σ and the colour are unchanged everywhere (σ and the SH
  coefficients are trilinear fields on a refinement of the old grid; colour = sigmoid of the
  interpolated SH, so also unchanged); negative raw densities (dead under relu) come back as 0,
  which does not change σ. With non-nested resolutions both agree with the old field at the new
  vertices only. Tested.
* Regulariser: total variation of density and SH (``tv_density``, ``tv_sh``), on the raw
  values so clamped vertices still feel their neighbours, over a random subset of
  ``tv_voxels`` live voxels per step (svox2 also samples), or all voxels when ``tv_voxels`` is
  null.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nvsbench.methods.encodings.sh import eval_sh, sh_basis, sh_dim
from nvsbench.methods.encodings.total_variation import total_variation
from nvsbench.methods.encodings.vertex_mask import VertexMask
from nvsbench.methods.fields.grid_base import GridField
from nvsbench.methods.fields.grid_optical_depth import ExactGridOpticalDepth
from nvsbench.methods.fields.schedule import upsample_schedule
from nvsbench.methods.numerics.interpolation import (
    as_resolution,
    channels_first,
    channels_last,
    gather_interpolate,
    gather_rows,
    upsample_grid,
)


def sampled_total_variation(flat: Tensor, resolution, voxel_mask: Tensor, n: int, generator):
    """Squared TV (as :func:`~methods.encodings.total_variation.total_variation`) over ``n``
    random live voxels' lower corners, an unbiased estimate of the masked full TV.

    Args:
        flat: channels-last vertex values ``[Rx * Ry * Rz, C]`` (x slowest).
        resolution: ``(Rx, Ry, Rz)``.
        voxel_mask: bool ``[Rx-1, Ry-1, Rz-1]`` live voxels.
    """
    live = voxel_mask.reshape(-1).nonzero(as_tuple=True)[0]
    if live.numel() == 0:
        return flat.sum() * 0.0
    pick = live[torch.randint(live.numel(), (n,), generator=generator).to(live.device)]
    _, vy, vz = voxel_mask.shape
    _, ry, rz = resolution
    i, rem = pick // (vy * vz), pick % (vy * vz)
    j, k = rem // vz, rem % vz
    base = (i * ry + j) * rz + k
    # one gather for the corner and its +x, +y, +z neighbours: one dense gradient, not four
    rows = gather_rows(flat, torch.stack([base, base + ry * rz, base + rz, base + 1]))  # [4, n, C]
    return (rows[1:] - rows[:1]).square().sum(dim=0).mean()


class Plenoxels(ExactGridOpticalDepth, GridField):
    """Density + SH grid with pruning, coarse-to-fine upsampling and TV.

    Args:
        aabb: ``[2, 3]`` scene box (the harness passes it).
        resolution: initial vertices per axis.
        upsample_to, upsample_at: resolutions and the fractions of training when to switch.
        sh_degree: SH degree of the colour (paper: 2, 9 coefficients per channel).
        init_density: initial vertex density.
        prune_at, prune_threshold, prune_dilation: pruning schedule and rule.
        tv_density, tv_sh, tv_voxels: TV weights and voxels sampled per step (null: all).
        lr_density, lr_sh: per-tensor learning rates (None: the harness lr).
        rmsprop_beta: None: the harness's Adam; a decay (paper: 0.95): RMSProp, as Adam with
            β1 = 0 and β2 = ``rmsprop_beta`` on both tensors.
    """

    def __init__(
        self,
        aabb=None,
        *,
        resolution=65,
        upsample_to=(),
        upsample_at=(),
        sh_degree: int = 2,
        init_density: float = 0.1,
        prune_at=(),
        prune_threshold: float = 0.05,
        prune_dilation: int = 1,
        tv_density: float = 0.0,
        tv_sh: float = 0.0,
        tv_voxels: int | None = 8192,
        lr_density: float | None = None,
        lr_sh: float | None = None,
        rmsprop_beta: float | None = None,
    ):
        super().__init__(aabb)
        res = as_resolution(resolution)
        self.upsample_to, self.upsample_at = upsample_schedule(upsample_to, upsample_at)
        self.sh_degree = int(sh_degree)
        self.n_sh = sh_dim(self.sh_degree)
        self.density_raw = nn.Parameter(torch.full((1, *res), float(init_density)))
        # channels-last [Rx, Ry, Rz, 3 * n_sh] (rows gather contiguously); 0 = grey at start
        self.sh = nn.Parameter(torch.zeros(*res, 3 * self.n_sh))
        self.mask = VertexMask(res)
        self.prune_at = [float(f) for f in prune_at]
        self.prune_threshold = float(prune_threshold)
        self.prune_dilation = int(prune_dilation)
        self.tv_density, self.tv_sh = float(tv_density), float(tv_sh)
        self.tv_voxels = None if tv_voxels is None else int(tv_voxels)
        # TV subsampling draws from its own generator, seeded from the global RNG the harness
        # seeds before building the field (so a cell's seed fixes it).
        self._tv_gen = torch.Generator().manual_seed(int(torch.randint(2**31 - 1, (1,))))
        self.lrs = {"density": lr_density, "sh": lr_sh}
        self.rmsprop_beta = None if rmsprop_beta is None else float(rmsprop_beta)

    @property
    def resolution(self) -> tuple[int, int, int]:
        return tuple(self.density_raw.shape[1:])

    def vertex_sigma(self) -> Tensor:
        """``[Rx, Ry, Rz]`` non-negative vertex densities ``relu(s) · M``."""
        return self.mask.masked(F.relu(self.density_raw[0]))

    def evaluate(self, x: Tensor, d: Tensor | None):
        """σ ``[n]`` (0 outside the box and in pruned voxels) and, with ``d``, rgb ``[n, 3]``
        = sigmoid of the interpolated SH at the view direction."""
        u, idx, w = self.corners(x)
        sigma = self.interpolate_vertex_sigma(u, idx, w)
        if d is None:
            return sigma, None
        coeffs = gather_interpolate(self.sh.reshape(-1, self.sh.shape[-1]), idx, w)
        coeffs = coeffs.reshape(-1, 3, self.n_sh)
        return sigma, torch.sigmoid(eval_sh(coeffs, sh_basis(d, self.sh_degree)))

    def occupied(self, x: Tensor) -> Tensor:
        """False outside the box and in voxels with no live vertex (σ ≡ 0 there)."""
        return self.mask.occupied(self.normalize(x))

    # ----------------------------------------------------------------------------- training
    def _tv(self, grid_cl: Tensor) -> Tensor:
        """TV of a channels-last grid ``[Rx, Ry, Rz, C]``."""
        if self.tv_voxels is None:
            voxels = None if self.mask.all_on else self.mask.voxel
            return total_variation(channels_first(grid_cl), voxels)
        flat = grid_cl.reshape(-1, grid_cl.shape[-1])
        return sampled_total_variation(
            flat, self.resolution, self.mask.voxel, self.tv_voxels, self._tv_gen
        )

    def regularizer(self) -> Tensor | None:
        terms = []
        if self.tv_density > 0:
            terms.append(self.tv_density * self._tv(self.density_raw[0, ..., None]))
        if self.tv_sh > 0:
            terms.append(self.tv_sh * self._tv(self.sh))
        return sum(terms) if terms else None

    def param_groups(self, lr: float) -> list[dict]:
        groups = [
            {"params": [self.density_raw], "lr": self.group_lr(lr, "density"), "name": "density"},
            {"params": [self.sh], "lr": self.group_lr(lr, "sh"), "name": "sh"},
        ]
        if self.rmsprop_beta is not None:
            # The paper's RMSProp: Adam without momentum (β1 = 0) is RMSProp with a
            # bias-corrected running mean of squared gradients (β2 = its decay).
            for g in groups:
                g["betas"] = (0.0, self.rmsprop_beta)
        return groups

    @torch.no_grad()
    def prune(self) -> None:
        """Switch off vertices below ``prune_threshold`` (with their whole neighbourhood)."""
        self.mask.prune(self.vertex_sigma(), self.prune_threshold, self.prune_dilation)
        # Dead vertices hold 0 so that a later upsampling or TV sees the field as it is.
        self.density_raw.mul_(self.mask.vertex.to(self.density_raw.dtype))

    @torch.no_grad()
    def upsample(self, resolution) -> None:
        """Resample density (non-negative vertex values) and SH to ``resolution``."""
        res = as_resolution(resolution)
        density = upsample_grid(self.vertex_sigma()[None], res)
        self.mask.upsample(res)
        self.density_raw = nn.Parameter(density.contiguous())
        self.sh = nn.Parameter(channels_last(upsample_grid(channels_first(self.sh), res)))


__all__ = ["Plenoxels", "sampled_total_variation"]
