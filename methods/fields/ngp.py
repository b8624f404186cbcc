"""Instant-NGP (Müller et al., "Instant Neural Graphics Primitives with a Multiresolution Hash
Encoding", SIGGRAPH 2022): hash encoding + tiny MLPs + an occupancy grid.

Density network: hash features ``[L · F]`` -> 1 hidden layer (64, ReLU) -> 16 outputs; the
first output through ``trunc_exp`` is σ, the other 15 are geometry features. Colour network:
``[SH_3(d) (16), geometry features (15)]`` -> 2 hidden layers (64, ReLU) -> 3 -> sigmoid
(paper §5.4 / Appendix).

The occupancy grid (paper §5.4, "accelerated ray marching") keeps, for each of ``G^3`` cells of
the box, an exponential moving average of the maximum density seen at random points in the
cell: every ``k`` steps ``ema ← max(decay · ema, σ(random point in cell))``, and a cell is
occupied when ``ema > min(σ_thr, mean(ema))``. σ_thr is the paper's: a step of
``diag / 1024`` across the box should have opacity ≥ 0.01 (``σ_thr = 0.01 · 1024 / diag``;
``0.01 · 1024 / √3`` for the paper's unit cube). During the warm-up fraction every cell counts
as occupied. The grid gives ``occupied(x)`` (integrators skip those samples) and
``ray_bounds`` (clip each ray to its first / last occupied cell).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from nvsbench.methods.encodings.hashgrid import HashGrid
from nvsbench.methods.encodings.sh import sh_basis, sh_dim
from nvsbench.methods.encodings.sparse_voxels import (
    first_last_hit,
    points_to_cells,
    ray_lattice_segments,
)
from nvsbench.methods.fields.base import Field
from nvsbench.methods.numerics.activations import trunc_exp
from nvsbench.methods.rays import Rays

# Reference marching steps across the box diagonal in the paper's occupancy threshold.
OCCUPANCY_REF_STEPS = 1024
# Geometry features passed from the density network to the colour network (16 outputs - σ).
DENSITY_OUTPUTS = 16


DENSITY_ACTIVATIONS = {"trunc_exp": trunc_exp, "softplus": nn.functional.softplus}


def _mlp(in_dim: int, hidden: int, n_hidden: int, out_dim: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    d = in_dim
    for _ in range(n_hidden):
        layers += [nn.Linear(d, hidden), nn.ReLU(inplace=True)]
        d = hidden
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class OccupancyGrid(nn.Module):
    """``G^3`` occupancy over a box from an EMA of the max density per cell.

    Args:
        aabb: ``[2, 3]``.
        resolution: ``G``.
        decay: EMA decay per update (paper: 0.95).
        threshold: σ above which a cell is occupied (capped at the grid's mean EMA).
    """

    def __init__(self, aabb: Tensor, resolution: int, decay: float, threshold: float):
        super().__init__()
        self.register_buffer("aabb", torch.as_tensor(aabb, dtype=torch.float32).reshape(2, 3))
        self.register_buffer("resolution", torch.tensor([resolution] * 3, dtype=torch.long))
        self.decay, self.threshold = decay, threshold
        self.register_buffer("ema", torch.zeros(resolution**3))
        self.register_buffer("mask", torch.ones(resolution**3, dtype=torch.bool))
        # False during warm-up (every cell counts as occupied); a buffer so checkpoints keep it.
        self.register_buffer("_warm", torch.tensor(False))

    @property
    def warm(self) -> bool:
        return bool(self._warm)

    @warm.setter
    def warm(self, value: bool) -> None:
        self._warm.fill_(bool(value))

    def cell_points(self, generator: torch.Generator | None = None) -> Tensor:
        """``[G^3, 3]`` one uniform random world point in every cell (C order)."""
        g = int(self.resolution[0])
        ax = torch.arange(g, device=self.ema.device, dtype=self.aabb.dtype)
        cells = torch.stack(torch.meshgrid(ax, ax, ax, indexing="ij"), dim=-1).reshape(-1, 3)
        jitter = torch.rand(cells.shape, generator=generator, dtype=cells.dtype).to(cells.device)
        return self.aabb[0] + (cells + jitter) / g * (self.aabb[1] - self.aabb[0])

    @torch.no_grad()
    def update(self, sigma: Tensor) -> None:
        """Fold new densities ``[G^3]`` (one per cell) into the EMA and re-threshold."""
        self.ema = torch.maximum(self.ema * self.decay, sigma.to(self.ema))
        self.mask = self.ema > min(self.threshold, float(self.ema.mean()))

    def occupied(self, x: Tensor) -> Tensor:
        """``[..., 3] -> bool [...]``; False outside the box."""
        flat = x.reshape(-1, 3)
        cell, _, inside = points_to_cells(flat, self.aabb.to(flat.dtype), self.resolution)
        g = int(self.resolution[0])
        occ = self.mask[(cell[:, 0] * g + cell[:, 1]) * g + cell[:, 2]] & inside
        return occ.reshape(x.shape[:-1])

    def ray_bounds(self, rays: Rays, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        t0, t1, cell, valid = ray_lattice_segments(rays, near, far, self.aabb, self.resolution)
        return first_last_hit(t0, t1, valid & self.mask[cell], near, far)


class NGP(Field):
    """Hash-encoded radiance field with an occupancy grid.

    Args:
        aabb: scene box ``[2, 3]``.
        n_levels, n_features, log2_table_size, base_resolution, max_resolution: the hash
            encoding (:class:`~methods.encodings.hashgrid.HashGrid`).
        hidden: width of both MLPs (paper 64).
        color_layers: hidden layers of the colour MLP (paper 2).
        sh_degree: direction encoding degree (paper 4 bands = degree 3, 16 coefficients).
        density_activation: ``"trunc_exp"`` (paper) or ``"softplus"``.
        occupancy_resolution: ``G`` (paper 128; 32-64 on CPU).
        occupancy_every: update the grid every this many steps (paper 16).
        occupancy_decay: EMA decay per update (paper 0.95).
        occupancy_opacity: opacity a reference step (diag / 1024) must reach to mark a cell.
        occupancy_warmup: fraction of training during which every cell counts as occupied.
        mlp_weight_decay: L2 on the MLP weights (paper 1e-6), via Adam's weight decay.
        seed: initialisation and the occupancy grid's random points.
    """

    def __init__(
        self,
        aabb: Tensor | list | None = None,
        n_levels: int = 16,
        n_features: int = 2,
        log2_table_size: int = 19,
        base_resolution: int = 16,
        max_resolution: int = 2048,
        hidden: int = 64,
        color_layers: int = 2,
        sh_degree: int = 3,
        density_activation: str = "trunc_exp",
        occupancy_resolution: int = 128,
        occupancy_every: int = 16,
        occupancy_decay: float = 0.95,
        occupancy_opacity: float = 0.01,
        occupancy_warmup: float = 0.05,
        mlp_weight_decay: float = 1e-6,
        seed: int = 0,
    ):
        super().__init__(aabb)
        if density_activation not in DENSITY_ACTIVATIONS:
            raise ValueError(
                f"NGP: density_activation must be one of {sorted(DENSITY_ACTIVATIONS)}, "
                f"got {density_activation!r}"
            )
        if occupancy_every < 1 or not (0.0 <= occupancy_warmup <= 1.0):
            raise ValueError("NGP: occupancy_every >= 1 and occupancy_warmup in [0, 1] required")
        gen = torch.Generator().manual_seed(seed)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.encoding = HashGrid(
                n_levels, n_features, log2_table_size, base_resolution, max_resolution
            )
            self.density_net = _mlp(self.encoding.out_dim, hidden, 1, DENSITY_OUTPUTS)
            self.sh_degree = sh_degree
            self.color_net = _mlp(sh_dim(sh_degree) + DENSITY_OUTPUTS - 1, hidden, color_layers, 3)
        self._activation = DENSITY_ACTIVATIONS[density_activation]
        diag = float((self.aabb[1] - self.aabb[0]).norm())
        threshold = occupancy_opacity * OCCUPANCY_REF_STEPS / diag
        self.grid = OccupancyGrid(self.aabb, occupancy_resolution, occupancy_decay, threshold)
        self.occupancy_every = occupancy_every
        self.occupancy_warmup = occupancy_warmup
        self.mlp_weight_decay = mlp_weight_decay
        self._generator = gen

    # ------------------------------------------------------------------------------ queries
    def _trunk(self, x: Tensor) -> Tensor:
        if x.shape[-1] != 3:
            raise ValueError(f"NGP: x must be [..., 3], got {tuple(x.shape)}")
        h = self.density_net(self.encoding(self.normalize(x.reshape(-1, 3))))
        return h.reshape(*x.shape[:-1], DENSITY_OUTPUTS)

    def density(self, x: Tensor) -> Tensor:
        """``[..., 3] -> σ [...]``."""
        return self._activation(self._trunk(x)[..., 0])

    def forward(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        """``x, d [..., 3] -> (σ [...], rgb [..., 3])``."""
        if d.shape != x.shape:
            raise ValueError(f"NGP: d {tuple(d.shape)} must match x {tuple(x.shape)}")
        h = self._trunk(x)
        sigma = self._activation(h[..., 0])
        color_in = torch.cat([sh_basis(d, self.sh_degree), h[..., 1:]], dim=-1)
        rgb = torch.sigmoid(self.color_net(color_in))
        return sigma, rgb

    def occupied(self, x: Tensor) -> Tensor:
        """``[..., 3] -> bool [...]`` from the occupancy grid (all True during warm-up)."""
        if not self.grid.warm:
            return torch.ones(x.shape[:-1], dtype=torch.bool, device=x.device)
        return self.grid.occupied(x)

    def ray_bounds(self, rays: Rays, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        """Clip ``[near, far]`` (``[n]``) to the first / last occupied grid cell."""
        if not self.grid.warm:
            return near, far
        return self.grid.ray_bounds(rays, near, far)

    # ----------------------------------------------------------------------------- training
    @torch.no_grad()
    def update_occupancy(self) -> None:
        pts = self.grid.cell_points(self._generator)
        self.grid.update(self.density(pts))

    def on_step(self, step: int, total_steps: int) -> bool:
        if step % self.occupancy_every == 0:
            self.update_occupancy()
            if (step + 1) >= self.occupancy_warmup * total_steps:
                self.grid.warm = True
        return False

    def param_groups(self, lr: float) -> list[dict]:
        mlp = [p for n, p in self.named_parameters() if not n.startswith("encoding.")]
        return [
            {"params": [self.encoding.table], "lr": lr},
            {"params": mlp, "lr": lr, "weight_decay": self.mlp_weight_decay},
        ]


__all__ = ["NGP", "OccupancyGrid"]
