"""NSVF: Neural Sparse Voxel Fields (Liu, Gu, Lin, Chua, Theobalt, NeurIPS 2020).

A sparse set of voxels with learnable embeddings at their vertices
(:class:`~methods.encodings.sparse_voxels.SparseVoxels`). A point's feature is the trilinear
interpolation of its voxel's 8 vertex embeddings, positionally encoded, then an MLP gives
density and a feature that, with the encoded view direction, gives colour (paper §3.1, eq. 5).
Space outside the occupied voxels is empty: ``occupied(x)`` is False there and
``ray_bounds`` clips each ray to its first voxel entry / last voxel exit.

Training schedule (paper §3.3), as fractions of ``total_steps``:
- self-pruning at ``prune_at``: σ is evaluated at ``prune_points^3`` fixed points per voxel and
  a voxel goes when ``min_j exp(-σ(p_j)) > prune_gamma`` (paper γ = 0.5). A prune that would
  remove every voxel is skipped.
- progressive subdivision at ``subdivide_at``: halve the voxel size (each voxel -> 8 children,
  children's vertex embeddings interpolated from the parent, so the field is unchanged).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from nvsbench.methods.encodings.positional import PositionalEncoding
from nvsbench.methods.encodings.sparse_voxels import SparseVoxels
from nvsbench.methods.fields.base import Field
from nvsbench.methods.rays import Rays

# Points per density evaluation chunk while pruning (bounds memory at large voxel counts).
PRUNE_CHUNK = 1 << 16


def _mlp(in_dim: int, hidden: int, n_hidden: int, out_dim: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    d = in_dim
    for _ in range(n_hidden):
        layers += [nn.Linear(d, hidden), nn.ReLU(inplace=True)]
        d = hidden
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


DENSITY_ACTIVATIONS = {"relu": torch.relu, "softplus": nn.functional.softplus}


class NSVF(Field):
    """Sparse voxel field with vertex embeddings.

    Args:
        aabb: scene box ``[2, 3]``; the voxel lattice covers it.
        resolution: initial voxels per axis (the paper starts from ~1000 voxels, ≈ 10^3).
        embed_dim: vertex embedding size (paper 32).
        init_std: embeddings start as N(0, init_std²).
        feature_frequencies: positional-encoding frequencies of the interpolated embedding
            (paper 6).
        dir_frequencies: positional-encoding frequencies of the view direction (paper 4).
        hidden: MLP width (paper 256).
        density_layers: hidden layers before the density head (paper 3 + 1 feature layer).
        color_layers: hidden layers of the colour head (paper 1... 3).
        density_activation: ``"relu"`` (paper) or ``"softplus"``.
        prune_at, subdivide_at: fractions of ``total_steps``.
        prune_every: also prune periodically, every this fraction of ``total_steps``
            (paper: every 2500 of 150k steps = 1/60); None = only at ``prune_at``.
        prune_gamma: γ of the pruning rule.
        prune_points: fixed evaluation points per voxel axis for pruning.
        embed_lr_scale: the embeddings' learning rate relative to the MLP's.
        seed: initialisation.
    """

    def __init__(
        self,
        aabb: Tensor | list | None = None,
        resolution: int = 16,
        embed_dim: int = 32,
        init_std: float = 0.1,
        feature_frequencies: int = 6,
        dir_frequencies: int = 4,
        hidden: int = 256,
        density_layers: int = 3,
        color_layers: int = 1,
        density_activation: str = "relu",
        prune_at: list[float] | tuple[float, ...] = (),
        subdivide_at: list[float] | tuple[float, ...] = (),
        prune_every: float | None = None,
        prune_gamma: float = 0.5,
        prune_points: int = 4,
        embed_lr_scale: float = 1.0,
        seed: int = 0,
    ):
        super().__init__(aabb)
        if density_activation not in DENSITY_ACTIVATIONS:
            raise ValueError(
                f"NSVF: density_activation must be one of {sorted(DENSITY_ACTIVATIONS)}, "
                f"got {density_activation!r}"
            )
        for name, fr in (("prune_at", prune_at), ("subdivide_at", subdivide_at)):
            if any(not (0.0 <= f <= 1.0) for f in fr):
                raise ValueError(f"NSVF: {name} must be fractions of total_steps, got {fr}")
        if prune_every is not None and not (0.0 < prune_every <= 1.0):
            raise ValueError(f"NSVF: prune_every must be a fraction in (0, 1], got {prune_every}")
        if prune_points < 1:
            raise ValueError(f"NSVF: prune_points must be >= 1, got {prune_points}")
        gen = torch.Generator().manual_seed(seed)
        self.voxels = SparseVoxels(self.aabb, resolution, embed_dim, init_std, generator=gen)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.feature_pe = PositionalEncoding(embed_dim, feature_frequencies)
            self.dir_pe = PositionalEncoding(3, dir_frequencies)
            self.density_net = _mlp(self.feature_pe.out_dim, hidden, density_layers, hidden + 1)
            self.color_net = _mlp(hidden + self.dir_pe.out_dim, hidden, color_layers, 3)
        self._activation = DENSITY_ACTIVATIONS[density_activation]
        self.hidden = hidden
        self.prune_at = sorted(float(f) for f in prune_at)
        self.subdivide_at = sorted(float(f) for f in subdivide_at)
        self.prune_every = prune_every
        self.prune_gamma = prune_gamma
        self.prune_points = prune_points
        self.embed_lr_scale = embed_lr_scale
        self._events_done: set[tuple[str, int]] = set()

    # ------------------------------------------------------------------------------ queries
    def _trunk(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """``x [n, 3]`` -> ``(raw density [n], feature [n, hidden])``; 0 outside voxels."""
        if x.ndim != 2 or x.shape[-1] != 3:
            raise ValueError(f"NSVF: x must be [n, 3], got {tuple(x.shape)}")
        emb, occ = self.voxels(x)
        h = self.density_net(self.feature_pe(emb))
        sigma = self._activation(h[:, 0]) * occ.to(h.dtype)
        return sigma, h[:, 1:]

    def density(self, x: Tensor) -> Tensor:
        """``[..., 3] -> σ [...]`` (0 outside the occupied voxels)."""
        sigma, _ = self._trunk(x.reshape(-1, 3))
        return sigma.reshape(x.shape[:-1])

    def forward(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        """``x, d [..., 3] -> (σ [...], rgb [..., 3])``."""
        if d.shape != x.shape:
            raise ValueError(f"NSVF: d {tuple(d.shape)} must match x {tuple(x.shape)}")
        sigma, feat = self._trunk(x.reshape(-1, 3))
        h = torch.cat([feat, self.dir_pe(d.reshape(-1, 3))], dim=-1)
        rgb = torch.sigmoid(self.color_net(h))
        return sigma.reshape(x.shape[:-1]), rgb.reshape(x.shape)

    def occupied(self, x: Tensor) -> Tensor:
        """``[..., 3] -> bool [...]``: inside an occupied voxel."""
        return self.voxels.occupied(x)

    def ray_bounds(self, rays: Rays, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        """``[near, far]`` (``[n]``) clipped to the first / last occupied voxel hit."""
        return self.voxels.ray_bounds(rays, near, far)

    # ----------------------------------------------------------------------------- training
    @torch.no_grad()
    def prune_mask(self) -> Tensor:
        """``[V]`` bool: voxels to keep (some fixed point has ``exp(-σ) <= γ``)."""
        pts = self.voxels.sample_points(self.prune_points)  # [V, p^3, 3]
        flat = pts.reshape(-1, 3)
        sigma = torch.cat([self.density(c) for c in flat.split(PRUNE_CHUNK)])
        transmittance = torch.exp(-sigma.reshape(pts.shape[:2]))
        return transmittance.amin(dim=1) <= self.prune_gamma

    @torch.no_grad()
    def prune(self) -> bool:
        """Apply self-pruning; returns True when voxels were removed."""
        keep = self.prune_mask()
        if bool(keep.all()) or not bool(keep.any()):
            return False
        self.voxels.prune_(keep)
        return True

    @torch.no_grad()
    def subdivide(self) -> None:
        self.voxels.subdivide_()

    def _due(self, kind: str, fractions: list[float], step: int, total_steps: int) -> bool:
        """Whether an event of ``kind`` is due after ``step`` (each fires once)."""
        due = False
        for i, f in enumerate(fractions):
            if (kind, i) not in self._events_done and step + 1 >= f * total_steps:
                self._events_done.add((kind, i))
                due = True
        return due

    def _periodic_prune_due(self, step: int, total_steps: int) -> bool:
        if self.prune_every is None:
            return False
        period = max(1, round(self.prune_every * total_steps))
        return (step + 1) % period == 0

    def on_step(self, step: int, total_steps: int) -> bool:
        changed = False
        due = self._due("prune", self.prune_at, step, total_steps)
        if due | self._periodic_prune_due(step, total_steps):
            changed |= self.prune()
        if self._due("subdivide", self.subdivide_at, step, total_steps):
            self.subdivide()
            changed = True
        return changed

    def param_groups(self, lr: float) -> list[dict]:
        mlp = [p for n, p in self.named_parameters() if not n.startswith("voxels.")]
        return [
            {"params": [self.voxels.embeddings], "lr": lr * self.embed_lr_scale},
            {"params": mlp, "lr": lr},
        ]


__all__ = ["NSVF"]
