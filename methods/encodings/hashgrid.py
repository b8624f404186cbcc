"""Multiresolution hash encoding (Müller et al., "Instant Neural Graphics Primitives", 2022, §3).

``L`` levels of a regular lattice over [0, 1]^3 with resolutions
``N_l = floor(N_min · b^l)`` (``l = 0..L-1``). Each level owns a table of ``F``-dimensional
features. A coarse level whose ``(N_l + 1)^3`` lattice vertices fit in ``2^T`` rows is indexed
densely (one row per vertex, no collisions); a finer level hashes its vertices into ``2^T`` rows
with the paper's spatial hash

    h(x) = (x_0 · π_0  ⊕  x_1 · π_1  ⊕  x_2 · π_2) mod 2^T,   π = (1, 2654435761, 805459861).

Features of the 8 vertices around a point are trilinearly interpolated per level and the levels
are concatenated, giving ``[n, L · F]``.

All levels share one concatenated table ``[Σ_l size_l, F]`` with per-level row offsets, so the
hot path is one gather of ``[n, L, 8]`` rows (no Python loop over levels). The slow reference
:func:`hash_encode_reference` loops over points, levels and corners for the tests.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from nvsbench.methods.numerics.interpolation import gather_rows

# The paper's per-dimension hash primes (§3, eq. 4); π_0 = 1 keeps memory coherence in x.
HASH_PRIMES = (1, 2654435761, 805459861)
# Initial table entries ~ U(-INIT_SCALE, INIT_SCALE) (paper §4: "U(-1e-4, 1e-4)"), small so the
# MLP sees near-zero features at the start and the encoding does not inject noise.
INIT_SCALE = 1e-4
# Points are clamped just inside [0, 1] so a point exactly on the upper face uses the last cell
# (its weight on the far vertices is then 1 up to this offset).
UPPER_CLAMP_EPS = 1e-6

# Corner offsets of a unit cell, ordered by bit pattern (bit k set -> +1 along axis k).
_CORNERS = torch.tensor([[(c >> k) & 1 for k in range(3)] for c in range(8)], dtype=torch.long)


def level_resolutions(n_levels: int, base_resolution: int, growth: float) -> list[int]:
    """``N_l = floor(N_min · b^l)`` for ``l = 0..n_levels-1``."""
    return [int(math.floor(base_resolution * growth**level)) for level in range(n_levels)]


def growth_factor(n_levels: int, base_resolution: int, max_resolution: int) -> float:
    """The paper's eq. 3: ``b = exp((ln N_max - ln N_min) / (L - 1))``."""
    if n_levels < 2:
        return 1.0
    return math.exp((math.log(max_resolution) - math.log(base_resolution)) / (n_levels - 1))


def spatial_hash(coords: Tensor, log2_table_size: int) -> Tensor:
    """The paper's hash of integer lattice coordinates ``[..., 3]`` (int64) -> ``[...]`` in
    ``[0, 2^T)``. Products stay below 2^63 for coordinates < 2^31 / ... (far above any
    resolution used here), and the xor then mask equals the paper's uint32 arithmetic mod 2^T."""
    h = coords[..., 0] * HASH_PRIMES[0]
    h = torch.bitwise_xor(h, coords[..., 1] * HASH_PRIMES[1])
    h = torch.bitwise_xor(h, coords[..., 2] * HASH_PRIMES[2])
    return torch.bitwise_and(h, (1 << log2_table_size) - 1)


class HashGrid(nn.Module):
    """Multiresolution hash encoding of points in [0, 1]^3.

    Args:
        n_levels: ``L``.
        n_features: ``F`` features per level.
        log2_table_size: ``T``; each hashed level has ``2^T`` rows.
        base_resolution: ``N_min``.
        max_resolution: ``N_max``; the growth factor ``b`` follows from the paper's eq. 3
            unless ``growth`` is given.
        growth: ``b`` directly (overrides ``max_resolution``).

    ``forward(x [n, 3] in [0, 1]^3) -> [n, L · F]``.
    """

    def __init__(
        self,
        n_levels: int = 16,
        n_features: int = 2,
        log2_table_size: int = 19,
        base_resolution: int = 16,
        max_resolution: int = 2048,
        growth: float | None = None,
    ):
        super().__init__()
        if n_levels < 1 or n_features < 1 or not (1 <= log2_table_size <= 30):
            raise ValueError(
                f"HashGrid: need n_levels >= 1, n_features >= 1, 1 <= log2_table_size <= 30; got "
                f"{n_levels}, {n_features}, {log2_table_size}"
            )
        if growth is None:
            growth = growth_factor(n_levels, base_resolution, max_resolution)
        self.n_levels, self.n_features, self.log2_table_size = n_levels, n_features, log2_table_size
        self.growth = float(growth)
        res = level_resolutions(n_levels, base_resolution, growth)
        if min(res) < 1:
            raise ValueError(f"HashGrid: every level resolution must be >= 1, got {res}")
        table = 1 << log2_table_size
        dense = [(r + 1) ** 3 <= table for r in res]
        sizes = [(r + 1) ** 3 if d else table for r, d in zip(res, dense, strict=True)]
        offsets = [0]
        for s in sizes[:-1]:
            offsets.append(offsets[-1] + s)
        self.resolutions = res
        self.sizes = sizes
        self.register_buffer("_res", torch.tensor(res, dtype=torch.long), persistent=False)
        self.register_buffer("_dense", torch.tensor(dense), persistent=False)
        self.register_buffer("_offsets", torch.tensor(offsets, dtype=torch.long), persistent=False)
        # Levels are ordered by resolution, so the densely indexed ones are a prefix.
        self._n_dense = sum(dense)
        # Per-corner row offsets of a dense level: dx + s·dy + s²·dz with s = N_l + 1, [Ld, 8].
        stride = torch.tensor([r + 1 for r in res[: self._n_dense]], dtype=torch.long)[:, None]
        delta = _CORNERS[:, 0] + stride * (_CORNERS[:, 1] + stride * _CORNERS[:, 2])
        self.register_buffer("_dense_corner_delta", delta.reshape(-1, 8), persistent=False)
        self.table = nn.Parameter(
            torch.empty(sum(sizes), n_features).uniform_(-INIT_SCALE, INIT_SCALE)
        )

    @property
    def out_dim(self) -> int:
        return self.n_levels * self.n_features

    def corner_indices(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Table rows and trilinear weights of the 8 vertices around each point at every level.

        Args:
            x: ``[n, 3]`` in [0, 1]^3 (clamped).

        Returns:
            ``(rows [n, L, 8] int64 into the concatenated table, weights [n, L, 8])``, corners
            in :data:`_CORNERS` order (index = x + 2 y + 4 z).
        """
        rows, w = self._corner_indices_lcn(x)
        return rows.permute(2, 0, 1), w.permute(2, 0, 1)

    def _corner_indices_lcn(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """As :meth:`corner_indices` but laid out ``[L, 8, n]`` (contiguous, points innermost).

        Both the dense index and the hash are separable per axis (a sum of per-axis terms, an
        xor of per-axis products), so the integer work is done on ``[L, n]`` per-axis terms and
        only the final combination is 8 wide: for dense levels one broadcast add of the
        constant per-corner offsets, for hashed levels two broadcast xors. Points are the
        innermost dimension of every intermediate, so each op streams contiguous memory.
        """
        if x.ndim != 2 or x.shape[-1] != 3:
            raise ValueError(f"HashGrid: x must be [n, 3] in [0, 1]^3, got {tuple(x.shape)}")
        n, n_levels, n_dense = x.shape[0], self.n_levels, self._n_dense
        xt = x.clamp(0.0, 1.0 - UPPER_CLAMP_EPS).t()  # [3, n]
        pos = xt[:, None, :] * self._res.to(x.dtype)[None, :, None]  # [3, L, n]
        base = pos.floor()
        frac = pos - base
        b = base.long()
        rows = torch.empty(n_levels, 8, n, dtype=torch.long, device=x.device)
        if n_dense > 0:
            s = (self._res[:n_dense] + 1)[:, None]  # [Ld, 1]
            idx0 = b[0, :n_dense] + s * (b[1, :n_dense] + s * b[2, :n_dense])
            idx0 += self._offsets[:n_dense, None]
            torch.add(idx0[:, None, :], self._dense_corner_delta[:, :, None], out=rows[:n_dense])
        if n_dense < n_levels:
            bx = b[0, n_dense:]
            hy = b[1, n_dense:] * HASH_PRIMES[1]
            hz = b[2, n_dense:] * HASH_PRIMES[2]
            hx2 = torch.stack([bx, bx + HASH_PRIMES[0]], dim=1)  # [Lh, 2, n]
            hy2 = torch.stack([hy, hy + HASH_PRIMES[1]], dim=1)
            hz2 = torch.stack([hz, hz + HASH_PRIMES[2]], dim=1)
            hzy = torch.bitwise_xor(hz2[:, :, None, :], hy2[:, None, :, :])  # [Lh, 2, 2, n]
            out = rows[n_dense:].view(n_levels - n_dense, 2, 2, 2, n)
            torch.bitwise_xor(hzy[:, :, :, None, :], hx2[:, None, None, :, :], out=out)
            out.bitwise_and_((1 << self.log2_table_size) - 1)
            out += self._offsets[n_dense:, None, None, None, None]
        wa = torch.stack([1.0 - frac, frac], dim=2)  # [3, L, 2, n]
        w = (wa[2][:, :, None, :] * wa[1][:, None, :, :])[:, :, :, None, :]
        w = w * wa[0][:, None, None, :, :]  # [L, 2(z), 2(y), 2(x), n]
        return rows, w.reshape(n_levels, 8, n)

    def forward(self, x: Tensor) -> Tensor:
        """``x [n, 3]`` in [0, 1]^3 -> features ``[n, L · F]`` (level-major)."""
        rows, w = self._corner_indices_lcn(x)
        feats = gather_rows(self.table, rows)  # [L, 8, n, F]
        out = (feats * w[..., None]).sum(dim=1)  # [L, n, F]
        return out.permute(1, 0, 2).reshape(x.shape[0], self.out_dim)


def hash_encode_reference(grid: HashGrid, x: Tensor) -> Tensor:
    """Slow, obviously-correct encoding: loops over points, levels and the 8 corners.

    Independent of :meth:`HashGrid.corner_indices` (Python integer arithmetic, the hash as a
    uint32 product mod 2^32 then mod 2^T as in the paper's C++ code)."""
    out = torch.zeros(x.shape[0], grid.out_dim, dtype=grid.table.dtype)
    table_rows = 1 << grid.log2_table_size
    for i in range(x.shape[0]):
        p = [min(max(float(v), 0.0), 1.0 - UPPER_CLAMP_EPS) for v in x[i]]
        for level, res in enumerate(grid.resolutions):
            offset = sum(grid.sizes[:level])
            dense = (res + 1) ** 3 <= table_rows
            base = [math.floor(v * res) for v in p]
            frac = [v * res - b for v, b in zip(p, base, strict=True)]
            acc = torch.zeros(grid.n_features, dtype=grid.table.dtype)
            for dz in (0, 1):
                for dy in (0, 1):
                    for dx in (0, 1):
                        c = (base[0] + dx, base[1] + dy, base[2] + dz)
                        if dense:
                            row = c[0] + (res + 1) * (c[1] + (res + 1) * c[2])
                        else:
                            h = 0
                            for k in range(3):
                                h ^= (c[k] * HASH_PRIMES[k]) % (1 << 32)
                            row = h % table_rows
                        wx = frac[0] if dx else 1 - frac[0]
                        wy = frac[1] if dy else 1 - frac[1]
                        wz = frac[2] if dz else 1 - frac[2]
                        acc = acc + wx * wy * wz * grid.table[offset + row].detach()
            f = grid.n_features
            out[i, level * f : (level + 1) * f] = acc
    return out


__all__ = [
    "HASH_PRIMES",
    "HashGrid",
    "growth_factor",
    "hash_encode_reference",
    "level_resolutions",
    "spatial_hash",
]
