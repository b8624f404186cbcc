"""DVGO (Sun, Sun, Chen, CVPR 2022): direct voxel grid optimisation, coarse then fine.

How the paper's two stages map to one training run of the harness: the harness trains one
field for ``total_steps`` with one optimiser. Steps ``[0, coarse_frac · total_steps)`` train the
*coarse* model (density grid + RGB grid, no network); the field renders with it. In
``on_step`` at step ``coarse_frac · total_steps`` the field (1) computes the coarse occupancy —
vertices whose coarse alpha over one fine voxel exceeds ``mask_alpha_threshold``, dilated by
``mask_dilation`` voxels, as a :class:`~methods.encodings.vertex_mask.VertexMask` on the coarse
grid — (2) freezes the coarse grids, (3) switches to the *fine* model (density grid + feature grid +
shallow MLP, view-dependent) and returns True so the harness rebuilds Adam with the fine
parameter groups. From then on the fine density is multiplied by the coarse occupancy, so
``occupied(x)`` (coarse-occupied voxels) is exact: σ is 0 wherever it is False and those points
are never evaluated. The harness's single exponential lr decay spans both stages (the paper
restarts the schedule for the fine stage). The paper also shrinks the fine box to the coarse
occupied bounding box; here the mask does the equivalent skipping.

Details:
* Shifted softplus density ``σ = softplus(s + shift)`` with
  ``shift = log(1 / (1 - α_init)^(1 / voxel) - 1)``, i.e. ``softplus(shift) · voxel =
  -log(1 - α_init)``: a raw value of 0 has opacity ``α_init`` across one voxel (``voxel`` is
  the world voxel size of that grid at its final resolution), so training starts near-empty.
* Progressive scaling: the fine grids are resampled trilinearly to ``fine_resolutions[i + 1]``
  at fractions ``fine_upsample_at[i]`` of training. What is preserved: the raw density and
  feature fields are trilinear fields, reproduced exactly when the resolutions are nested
  (``R' - 1`` a multiple of ``R - 1``) and at the new vertices otherwise; σ (activation after
  interpolation, and the mask lives on the coarse grid) and rgb (the MLP is unchanged) follow
  the raw fields, so with nested resolutions the whole fine field is unchanged. Tested.
* ``DVGO`` interpolates then activates (the paper's "post-activation", sharp surfaces, no closed
  form optical depth). :class:`DVGOVertexDensity` activates the vertex values first,
  ``σ = trilinear(softplus(s + shift) · M)``, with the fine mask on fine vertices, so both stages
  have the exact ``optical_depth`` of :mod:`methods.fields.grid_optical_depth` (shared code).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nvsbench.methods.encodings.vertex_mask import (
    VertexMask,
    dilate_vertex_mask,
    vertex_mask_from_voxels,
)
from nvsbench.methods.fields.grid_base import GridField
from nvsbench.methods.fields.grid_optical_depth import ExactGridOpticalDepth
from nvsbench.methods.fields.schedule import events_at
from nvsbench.methods.networks import ColorMLP
from nvsbench.methods.numerics.activations import inverse_softplus
from nvsbench.methods.numerics.interpolation import (
    as_resolution,
    channels_first,
    channels_last,
    gather_interpolate,
    inside_unit_box,
    upsample_grid,
)


def density_shift(alpha_init: float, voxel: float) -> float:
    """DVGO's softplus shift: ``log(1 / (1 - α_init)^(1 / voxel) - 1)`` so that
    ``1 - exp(-softplus(shift) · voxel) = α_init``."""
    if not 0.0 < alpha_init < 1.0 or voxel <= 0:
        raise ValueError(f"need 0 < alpha_init < 1 and voxel > 0, got {alpha_init}, {voxel}")
    return math.log(math.expm1(-math.log1p(-alpha_init) / voxel))


class DVGO(GridField):
    """Coarse (density + RGB grids) then fine (density + feature grids + MLP) in one run.

    Args:
        aabb: ``[2, 3]`` scene box (the harness passes it).
        coarse_resolution: vertices per axis of the coarse grids.
        coarse_frac: fraction of training spent in the coarse stage.
        fine_resolutions: fine grid resolutions, the first used from the start of the stage.
        fine_upsample_at: fractions of training at which the fine grids move to the next
            resolution (``len(fine_resolutions) - 1`` entries).
        feature_dim, view_degree, hidden, mlp_layers: fine colour features and MLP (view
            direction as SH of ``view_degree``; the paper uses a positional encoding).
        alpha_init_coarse, alpha_init_fine: opacity per voxel of a zero raw density.
        mask_alpha_threshold, mask_dilation: coarse occupancy rule.
        fine_init_from_coarse: start the fine density from the coarse one (resampled, same σ)
            instead of near-empty (the paper starts empty; short CPU budgets benefit).
        lr_density, lr_color, lr_features, lr_mlp: per-group learning rates (None: harness lr).
    """

    activate_vertices = False

    def __init__(
        self,
        aabb=None,
        *,
        coarse_resolution=33,
        coarse_frac: float = 0.25,
        fine_resolutions=(33, 65),
        fine_upsample_at=(0.5,),
        feature_dim: int = 12,
        view_degree: int | None = 2,
        hidden: int = 64,
        mlp_layers: int = 1,
        alpha_init_coarse: float = 1e-6,
        alpha_init_fine: float = 1e-2,
        mask_alpha_threshold: float = 1e-3,
        mask_dilation: int = 1,
        fine_init_from_coarse: bool = False,
        lr_density: float | None = None,
        lr_color: float | None = None,
        lr_features: float | None = None,
        lr_mlp: float | None = None,
    ):
        super().__init__(aabb)
        cres = as_resolution(coarse_resolution)
        self.fine_resolutions = [as_resolution(r) for r in fine_resolutions]
        self.fine_upsample_at = [float(f) for f in fine_upsample_at]
        if len(self.fine_upsample_at) != len(self.fine_resolutions) - 1:
            raise ValueError(
                f"fine_upsample_at needs len(fine_resolutions) - 1 = "
                f"{len(self.fine_resolutions) - 1} entries, got {list(fine_upsample_at)}"
            )
        if not 0.0 <= coarse_frac < 1.0:
            raise ValueError(f"coarse_frac must be in [0, 1), got {coarse_frac}")
        self.coarse_frac = float(coarse_frac)
        size = (self.aabb[1] - self.aabb[0]).tolist()

        def voxel(res):
            return sum(s / (r - 1) for s, r in zip(size, res, strict=True)) / 3.0

        self.fine_voxel = voxel(self.fine_resolutions[-1])
        self.shift_coarse = density_shift(alpha_init_coarse, voxel(cres))
        self.shift_fine = density_shift(alpha_init_fine, self.fine_voxel)
        self.mask_alpha_threshold = float(mask_alpha_threshold)
        self.mask_dilation = int(mask_dilation)
        self.fine_init_from_coarse = bool(fine_init_from_coarse)
        self.coarse_density = nn.Parameter(torch.zeros(1, *cres))
        # multi-channel grids channels-last [Rx, Ry, Rz, C] (rows gather contiguously)
        self.coarse_color = nn.Parameter(torch.zeros(*cres, 3))
        fres = self.fine_resolutions[0]
        self.fine_density = nn.Parameter(torch.zeros(1, *fres))
        self.fine_features = nn.Parameter(torch.zeros(*fres, feature_dim))
        self.color = ColorMLP(feature_dim, view_degree, hidden, mlp_layers)
        self.coarse_mask = VertexMask(cres)  # occupancy from the coarse stage (all on before)
        self.fine_mask = VertexMask(fres)  # used by the vertex-density variant only
        self.register_buffer("stage", torch.zeros((), dtype=torch.long))  # 0 coarse, 1 fine
        self.lrs = {
            "density": lr_density,
            "color": lr_color,
            "features": lr_features,
            "mlp": lr_mlp,
        }

    @property
    def fine(self) -> bool:
        return bool(self.stage.item() == 1)

    @property
    def resolution(self) -> tuple[int, int, int]:
        """Vertices per axis of the current stage's grids."""
        return tuple((self.fine_density if self.fine else self.coarse_density).shape[1:])

    # ----------------------------------------------------------------------------- field
    def _vertex_sigma(self, raw: Tensor, shift: float, mask: VertexMask) -> Tensor:
        return mask.masked(F.softplus(raw[0] + shift))

    def _sigma(self, u: Tensor, idx: Tensor, w: Tensor, fine: bool) -> Tensor:
        raw = self.fine_density if fine else self.coarse_density
        shift = self.shift_fine if fine else self.shift_coarse
        sigma = F.softplus(gather_interpolate(raw.reshape(-1, 1), idx, w)[:, 0] + shift)
        keep = self.coarse_mask.occupied(u) if fine else inside_unit_box(u)
        return sigma * keep.to(sigma.dtype)

    def evaluate(self, x: Tensor, d: Tensor | None):
        """σ ``[n]`` and, with ``d``, rgb ``[n, 3]`` of the current stage (0 outside the box
        and, in the fine stage, outside the coarse occupancy)."""
        fine = self.fine
        u, idx, w = self.corners(x)
        sigma = self._sigma(u, idx, w, fine)
        if d is None:
            return sigma, None
        if not fine:
            flat = self.coarse_color.reshape(-1, 3)
            return sigma, torch.sigmoid(gather_interpolate(flat, idx, w))
        flat = self.fine_features.reshape(-1, self.fine_features.shape[-1])
        return sigma, self.color(gather_interpolate(flat, idx, w), d)

    def occupied(self, x: Tensor) -> Tensor:
        """Coarse stage: inside the box. Fine stage: in a coarse-occupied voxel."""
        return self.coarse_mask.occupied(self.normalize(x))

    # ----------------------------------------------------------------------------- training
    def param_groups(self, lr: float) -> list[dict]:
        def group(name, params):
            return {"params": params, "lr": self.group_lr(lr, name), "name": name}

        if not self.fine:
            return [group("density", [self.coarse_density]), group("color", [self.coarse_color])]
        return [
            group("density", [self.fine_density]),
            group("features", [self.fine_features]),
            group("mlp", list(self.color.parameters())),
        ]

    def on_step(self, step: int, total_steps: int) -> bool:
        replaced = False
        if not self.fine and events_at(step, total_steps, [self.coarse_frac]):
            self.start_fine_stage()
            replaced = True
        for i in events_at(step, total_steps, self.fine_upsample_at):
            self.upsample_fine(self.fine_resolutions[i + 1])
            replaced = True
        return replaced

    @torch.no_grad()
    def coarse_vertex_keep(self) -> Tensor:
        """Bool ``[Rc, Rc, Rc]``: coarse vertices whose alpha over one fine voxel exceeds the
        threshold, dilated."""
        sigma = F.softplus(self.coarse_density[0] + self.shift_coarse)
        alpha = -torch.expm1(-sigma * self.fine_voxel)
        return dilate_vertex_mask(alpha > self.mask_alpha_threshold, self.mask_dilation)

    @torch.no_grad()
    def start_fine_stage(self) -> None:
        """Coarse occupancy → mask, freeze the coarse grids, render with the fine model."""
        self.coarse_mask.set(self.coarse_vertex_keep())
        if self.fine_init_from_coarse:
            res = tuple(self.fine_density.shape[1:])
            raw = upsample_grid(self.coarse_density + self.shift_coarse, res) - self.shift_fine
            self.fine_density.copy_(raw)
        self.coarse_density.requires_grad_(False)
        self.coarse_color.requires_grad_(False)
        self.stage.fill_(1)

    @torch.no_grad()
    def upsample_fine(self, resolution) -> None:
        res = as_resolution(resolution)
        self.fine_density = nn.Parameter(upsample_grid(self.fine_density, res).contiguous())
        self.fine_features = nn.Parameter(self._upsampled_features(res))
        self.fine_mask = VertexMask(res)

    def _upsampled_features(self, res) -> Tensor:
        return channels_last(upsample_grid(channels_first(self.fine_features), res))


class DVGOVertexDensity(ExactGridOpticalDepth, DVGO):
    """DVGO with the activation before interpolation, ``σ = trilinear(softplus(s + shift) · M)``,
    giving both stages an exact ``optical_depth`` (shared with ours_grid and Plenoxels).

    The fine mask lives on the fine vertices: a fine vertex is live when it is a corner of a
    fine voxel whose centre is coarse-occupied; a fine voxel with no live corner has σ ≡ 0 and
    ``occupied`` False. Progressive scaling resamples ``softplus(s + shift) · M`` and stores its
    inverse softplus minus the shift, so with nested resolutions σ is unchanged (to float
    rounding) and the colour exactly.
    """

    activate_vertices = True

    def vertex_sigma(self) -> Tensor:
        """``[Rx, Ry, Rz]`` non-negative vertex densities of the current stage."""
        if self.fine:
            return self._vertex_sigma(self.fine_density, self.shift_fine, self.fine_mask)
        return self._vertex_sigma(self.coarse_density, self.shift_coarse, self.coarse_mask)

    def _sigma(self, u: Tensor, idx: Tensor, w: Tensor, fine: bool) -> Tensor:
        return self.interpolate_vertex_sigma(u, idx, w)

    def occupied(self, x: Tensor) -> Tensor:
        u = self.normalize(x)
        return self.fine_mask.occupied(u) if self.fine else inside_unit_box(u)

    @torch.no_grad()
    def _fine_mask_from_coarse(self, res) -> VertexMask:
        axes = [(torch.arange(r - 1, dtype=torch.float32) + 0.5) / (r - 1) for r in res]
        centres = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1)
        occupied_voxels = self.coarse_mask.occupied(centres.to(self.aabb.device))
        mask = VertexMask(res).to(self.aabb.device)
        mask.set(vertex_mask_from_voxels(occupied_voxels))
        return mask

    @torch.no_grad()
    def start_fine_stage(self) -> None:
        super().start_fine_stage()
        self.fine_mask = self._fine_mask_from_coarse(tuple(self.fine_density.shape[1:]))

    @torch.no_grad()
    def upsample_fine(self, resolution) -> None:
        res = as_resolution(resolution)
        if not self.fine:  # still coarse: the fine grid is untrained, resample raw values
            super().upsample_fine(res)
            return
        v = self._vertex_sigma(self.fine_density, self.shift_fine, self.fine_mask).double()
        raw = inverse_softplus(upsample_grid(v[None], res)) - self.shift_fine
        self.fine_mask.upsample(res)
        self.fine_density = nn.Parameter(raw.to(self.fine_density.dtype).contiguous())
        self.fine_features = nn.Parameter(self._upsampled_features(res))


__all__ = ["DVGO", "DVGOVertexDensity", "density_shift"]
