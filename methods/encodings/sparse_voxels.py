"""A sparse set of voxels on a regular lattice with embeddings at their vertices (NSVF, Liu et
al. 2020, §3).

The box ``aabb`` is split into ``R^3`` cells of size ``h = (max - min) / R``. A subset of the
cells is *occupied*; each occupied voxel has 8 corner vertices, and an embedding is stored once
per unique vertex, so neighbouring voxels share the embeddings of their common face. Inside a
voxel the embedding is the trilinear interpolation of its 8 vertex embeddings, so the encoded
function is continuous across shared faces.

Lookups go through a dense index volume ``[R, R, R]`` (cell -> voxel id, or -1 when empty), so
``point -> voxel`` is one ``floor`` and one gather. Rays meet the lattice by the exact plane
crossing method of :func:`ray_lattice_segments`: every crossing of a lattice plane along the ray
is a segment boundary, and the segment between two consecutive crossings lies in exactly one
cell (the one holding its midpoint). That is vectorised over rays with no Python loop, and is
shared with any other lattice occupancy structure (e.g. the Instant-NGP occupancy grid).

Structure changes, both used by NSVF's training schedule, keep the encoded function:
:meth:`SparseVoxels.prune_` drops voxels (shared vertices survive if any kept voxel uses them)
and :meth:`SparseVoxels.subdivide_` halves the voxel size, giving each child's new vertices the
trilinear interpolation of the parent's embeddings (exact: a trilinear function restricted to a
sub-box is trilinear in it, so the field is unchanged at that moment).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from nvsbench.methods.numerics.interpolation import gather_rows
from nvsbench.methods.rays import Rays

# Segments shorter than this (in units of t, i.e. world length for unit directions) are
# dropped: they come from coincident plane crossings (ray through a lattice edge / corner) and
# from the clamping of crossings outside [near, far] onto its ends, and carry no volume.
MIN_SEGMENT = 1e-7
# Ray direction components below this are treated as parallel to that axis's planes (never
# crossing them), avoiding inf·0 in the plane parameters.
PARALLEL_EPS = 1e-12
# Points are mapped to cells with a floor; a point within this fraction of a cell of the box
# faces counts as inside (so points on the box surface, e.g. ray entries, find their voxel).
BOX_TOLERANCE = 1e-6

# Corner offsets of a unit cell, ordered by bit pattern (bit k set -> +1 along axis k).
CORNERS = torch.tensor([[(c >> k) & 1 for k in range(3)] for c in range(8)], dtype=torch.long)


def _as_res(resolution, device=None) -> Tensor:
    res = torch.as_tensor(resolution, dtype=torch.long, device=device).reshape(-1)
    if res.numel() == 1:
        res = res.expand(3)
    if res.numel() != 3 or bool((res < 1).any()):
        raise ValueError(f"resolution must be a positive int or 3 ints, got {resolution}")
    return res.clone()


def trilinear_weights(frac: Tensor) -> Tensor:
    """Weights ``[..., 8]`` of the 8 corners (order :data:`CORNERS`) at local coordinates
    ``frac [..., 3]`` in [0, 1]^3."""
    c = CORNERS.to(device=frac.device, dtype=frac.dtype)
    w = frac[..., None, :] * c + (1.0 - frac[..., None, :]) * (1.0 - c)
    return w.prod(dim=-1)


def points_to_cells(x: Tensor, aabb: Tensor, resolution: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Lattice cell of points.

    Args:
        x: ``[n, 3]`` world points.
        aabb: ``[2, 3]``.
        resolution: ``[3]`` cells per axis.

    Returns:
        ``(cell [n, 3] int64 clamped into the lattice, frac [n, 3] local coordinates in [0, 1],
        inside [n] bool)``.
    """
    res_f = resolution.to(x.dtype)
    u = (x - aabb[0]) / (aabb[1] - aabb[0]) * res_f  # lattice units
    inside = ((u >= -BOX_TOLERANCE) & (u <= res_f + BOX_TOLERANCE)).all(dim=-1)
    cell = u.floor().clamp(min=torch.zeros_like(res_f), max=res_f - 1)
    frac = (u - cell).clamp(0.0, 1.0)
    return cell.long(), frac, inside


def ray_lattice_segments(
    rays: Rays, near: Tensor, far: Tensor, aabb: Tensor, resolution
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Cut each ray's ``[near, far]`` at every lattice plane it crosses.

    Args:
        rays: ``n`` rays (unit directions).
        near, far: ``[n]``; should lie inside the box (as from a slab test against ``aabb``).
        aabb: ``[2, 3]``.
        resolution: cells per axis (int or 3 ints).

    Returns:
        ``(t_start [n, S], t_end [n, S], cell [n, S] int64 linear cell index x·R1·R2 + y·R2 + z,
        valid [n, S] bool)`` with ``S = Σ_k (R_k + 1) + 1``; segments are sorted along the ray,
        cover ``[near, far]`` and each valid one lies in the one cell ``cell``. Invalid segments
        (zero length, or outside the box) have ``cell = 0`` and must be ignored.
    """
    o, d = rays.origins, rays.directions
    if o.ndim != 2 or o.shape[-1] != 3 or d.shape != o.shape:
        raise ValueError(f"rays must be [n, 3] origins and directions, got {tuple(o.shape)}")
    if near.shape != (o.shape[0],) or far.shape != near.shape:
        raise ValueError(f"near / far must be [{o.shape[0]}], got {tuple(near.shape)}")
    aabb = aabb.to(o)
    res = _as_res(resolution, device=o.device)
    size = (aabb[1] - aabb[0]) / res.to(o.dtype)
    ts = [near[:, None], far[:, None]]
    for k in range(3):
        j = torch.arange(int(res[k]) + 1, device=o.device, dtype=o.dtype)
        planes = aabb[0, k] + size[k] * j
        dk = d[:, k : k + 1]
        parallel = dk.abs() < PARALLEL_EPS
        safe = torch.where(parallel, torch.ones_like(dk), dk)
        t = (planes[None, :] - o[:, k : k + 1]) / safe
        ts.append(torch.where(parallel, far[:, None], t))
    t_all = torch.cat(ts, dim=1)
    t_all = torch.maximum(torch.minimum(t_all, far[:, None]), near[:, None]).sort(dim=1).values
    t0, t1 = t_all[:, :-1], t_all[:, 1:]
    mid = 0.5 * (t0 + t1)
    pts = o[:, None, :] + mid[..., None] * d[:, None, :]
    cell, _, inside = points_to_cells(pts.reshape(-1, 3), aabb, res)
    cell = cell.reshape(*mid.shape, 3)
    inside = inside.reshape(mid.shape)
    lin = (cell[..., 0] * res[1] + cell[..., 1]) * res[2] + cell[..., 2]
    valid = inside & ((t1 - t0) > MIN_SEGMENT)
    return t0, t1, torch.where(valid, lin, torch.zeros_like(lin)), valid


def first_last_hit(
    t_start: Tensor, t_end: Tensor, hit: Tensor, near: Tensor, far: Tensor
) -> tuple[Tensor, Tensor]:
    """Clip ``[near, far]`` (``[n]``) to the first start and last end of the ``hit`` segments
    (``[n, S]``). Rays with no hit get the empty interval ``near' = far' = far``."""
    inf = torch.full_like(t_start, float("inf"))
    first = torch.where(hit, t_start, inf).amin(dim=1)
    last = torch.where(hit, t_end, -inf).amax(dim=1)
    any_hit = hit.any(dim=1)
    new_near = torch.where(any_hit, first.clamp(min=near, max=far), far)
    new_far = torch.where(any_hit, last.clamp(min=near, max=far), far)
    return new_near, new_far


def ray_box_intervals_reference(
    rays: Rays, near: Tensor, far: Tensor, box_min: Tensor, box_max: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """Brute-force slab test of every ray against every box: ``[n]`` rays, ``[V, 3]`` boxes ->
    ``(t_in [n, V], t_out [n, V], hit [n, V])`` with the interval clipped to ``[near, far]``
    and ``hit`` when it has positive length (> :data:`MIN_SEGMENT`)."""
    o, d = rays.origins[:, None, :], rays.directions[:, None, :]
    safe = torch.where(d.abs() < PARALLEL_EPS, torch.full_like(d, PARALLEL_EPS), d)
    ta = (box_min[None] - o) / safe
    tb = (box_max[None] - o) / safe
    t_in = torch.minimum(ta, tb).amax(dim=-1).maximum(near[:, None])
    t_out = torch.maximum(ta, tb).amin(dim=-1).minimum(far[:, None])
    return t_in, t_out, (t_out - t_in) > MIN_SEGMENT


class SparseVoxels(nn.Module):
    """Occupied voxels of an ``R^3`` lattice over ``aabb`` with per-vertex embeddings.

    Args:
        aabb: ``[2, 3]`` box.
        resolution: cells per axis (int or 3 ints).
        embed_dim: ``C``, embedding size per vertex.
        init_std: embeddings start as N(0, init_std²).
        cells: ``[V, 3]`` int cell coordinates of the occupied voxels (default: all cells).
        generator: for the initial embeddings.

    Buffers: ``cells [V, 3]``, ``voxel_vertices [V, 8]`` (rows of ``embeddings``, corner
    order :data:`CORNERS`), ``vertex_keys [P]`` (sorted linear vertex indices on the
    ``(R+1)^3`` vertex lattice), ``index_volume [R0, R1, R2]`` (voxel id or -1).
    Parameter: ``embeddings [P, C]``.
    """

    def __init__(
        self,
        aabb: Tensor | list,
        resolution=16,
        embed_dim: int = 16,
        init_std: float = 0.1,
        cells: Tensor | None = None,
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        aabb = torch.as_tensor(aabb, dtype=torch.float32).reshape(2, 3)
        self.register_buffer("aabb", aabb)
        res = _as_res(resolution)
        if cells is None:
            axes = [torch.arange(int(r)) for r in res]
            cells = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, 3)
        self.embed_dim = embed_dim
        self.register_buffer("resolution", res)
        self._set_cells(torch.as_tensor(cells, dtype=torch.long))
        p = self.vertex_keys.shape[0]
        emb = torch.randn(p, embed_dim, generator=generator) * init_std
        self.embeddings = nn.Parameter(emb)

    # ----------------------------------------------------------------------------- structure
    def _vertex_key(self, v: Tensor, res: Tensor | None = None) -> Tensor:
        r = (self.resolution if res is None else res) + 1
        return (v[..., 0] * r[1] + v[..., 1]) * r[2] + v[..., 2]

    def _set_cells(self, cells: Tensor) -> None:
        """Rebuild every index buffer for the voxel set ``cells [V, 3]`` (no embeddings)."""
        res = self.resolution
        dev = res.device
        if cells.ndim != 2 or cells.shape[-1] != 3:
            raise ValueError(f"cells must be [V, 3] ints, got {tuple(cells.shape)}")
        if cells.numel() and (bool((cells < 0).any()) or bool((cells >= res).any())):
            raise ValueError(f"cells must lie in the lattice [0, {res.tolist()})")
        corners = cells[:, None, :] + CORNERS.to(dev)  # [V, 8, 3]
        keys = self._vertex_key(corners)
        vertex_keys, inverse = torch.unique(keys.reshape(-1), sorted=True, return_inverse=True)
        index_volume = torch.full(tuple(res.tolist()), -1, dtype=torch.long, device=dev)
        ids = torch.arange(cells.shape[0], device=dev)
        index_volume[cells[:, 0], cells[:, 1], cells[:, 2]] = ids
        for name, value in (
            ("cells", cells),
            ("voxel_vertices", inverse.reshape(-1, 8)),
            ("vertex_keys", vertex_keys),
            ("index_volume", index_volume),
        ):
            if name in self._buffers:
                self._buffers[name] = value
            else:
                self.register_buffer(name, value)

    @property
    def n_voxels(self) -> int:
        return int(self.cells.shape[0])

    @property
    def voxel_size(self) -> Tensor:
        """``[3]`` world size of a voxel."""
        return (self.aabb[1] - self.aabb[0]) / self.resolution.to(self.aabb.dtype)

    def voxel_bounds(self) -> tuple[Tensor, Tensor]:
        """``(min [V, 3], max [V, 3])`` world corners of every occupied voxel."""
        lo = self.aabb[0] + self.cells.to(self.aabb.dtype) * self.voxel_size
        return lo, lo + self.voxel_size

    # ------------------------------------------------------------------------------- lookups
    def lookup(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Voxel of each point.

        Args:
            x: ``[n, 3]`` world points.

        Returns:
            ``(voxel_id [n] int64, -1 where the cell is empty or outside the box,
            frac [n, 3] local coordinates in the cell)``.
        """
        if x.ndim != 2 or x.shape[-1] != 3:
            raise ValueError(f"SparseVoxels.lookup: x must be [n, 3], got {tuple(x.shape)}")
        cell, frac, inside = points_to_cells(x, self.aabb.to(x.dtype), self.resolution)
        vid = self.index_volume[cell[:, 0], cell[:, 1], cell[:, 2]]
        return torch.where(inside, vid, torch.full_like(vid, -1)), frac

    def lookup_reference(self, x: Tensor) -> Tensor:
        """Brute force: the first occupied voxel whose closed box contains each point, [n]
        (-1 if none). Points on a shared face may match either neighbour; tests avoid faces."""
        lo, hi = self.voxel_bounds()
        inside = ((x[:, None, :] >= lo[None]) & (x[:, None, :] < hi[None])).all(dim=-1)
        has = inside.any(dim=1)
        first = inside.to(torch.int8).argmax(dim=1)
        return torch.where(has, first, torch.full_like(first, -1))

    def occupied(self, x: Tensor) -> Tensor:
        """``[..., 3] -> bool [...]``: the point lies in an occupied voxel."""
        vid, _ = self.lookup(x.reshape(-1, 3))
        return (vid >= 0).reshape(x.shape[:-1])

    def interpolate(self, voxel_id: Tensor, frac: Tensor) -> Tensor:
        """Trilinear interpolation of the vertex embeddings: ``voxel_id [n]`` (all ≥ 0),
        ``frac [n, 3]`` -> ``[n, C]``."""
        rows = self.voxel_vertices[voxel_id]  # [n, 8]
        w = trilinear_weights(frac)  # [n, 8]
        return (gather_rows(self.embeddings, rows) * w[..., None]).sum(dim=-2)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """``x [n, 3]`` -> ``(embedding [n, C], occupied [n])``; embedding is 0 outside."""
        vid, frac = self.lookup(x)
        occ = vid >= 0
        emb = self.interpolate(vid.clamp(min=0), frac)
        return emb * occ[:, None].to(emb.dtype), occ

    def interpolate_reference(self, x: Tensor) -> Tensor:
        """Slow reference: per point, find the voxel by brute force, and interpolate its 8
        vertices found by their lattice coordinates (not through ``voxel_vertices``)."""
        out = torch.zeros(x.shape[0], self.embed_dim, dtype=self.embeddings.dtype)
        vids = self.lookup_reference(x)
        size = self.voxel_size
        for i in range(x.shape[0]):
            v = int(vids[i])
            if v < 0:
                continue
            cell = self.cells[v]
            local = (x[i] - self.aabb[0]) / size - cell.to(x.dtype)
            for c in range(8):
                corner = cell + CORNERS[c]
                row = int(torch.searchsorted(self.vertex_keys, self._vertex_key(corner)))
                w = 1.0
                for k in range(3):
                    w = w * (local[k] if CORNERS[c, k] else 1.0 - local[k])
                out[i] += w * self.embeddings[row].detach()
        return out

    # ------------------------------------------------------------------------ ray traversal
    def ray_segments(self, rays: Rays, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The voxels each ray crosses, in order: ``(t_start [n, S], t_end [n, S],
        voxel_id [n, S])`` with ``voxel_id = -1`` for empty or invalid segments."""
        t0, t1, cell, valid = ray_lattice_segments(rays, near, far, self.aabb, self.resolution)
        vid = self.index_volume.reshape(-1)[cell]
        return t0, t1, torch.where(valid, vid, torch.full_like(vid, -1))

    def ray_bounds(self, rays: Rays, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        """``[near, far]`` clipped to the first entry / last exit of occupied voxels."""
        t0, t1, vid = self.ray_segments(rays, near, far)
        return first_last_hit(t0, t1, vid >= 0, near, far)

    def ray_bounds_reference(self, rays: Rays, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        """Brute force over all voxels' boxes (small voxel counts only)."""
        lo, hi = self.voxel_bounds()
        t_in, t_out, hit = ray_box_intervals_reference(rays, near, far, lo, hi)
        return first_last_hit(t_in, t_out, hit, near, far)

    # ------------------------------------------------------------------- structure changes
    @torch.no_grad()
    def prune_(self, keep: Tensor) -> None:
        """Keep only voxels with ``keep [V]`` True; vertex embeddings of kept voxels are kept
        unchanged (a new ``embeddings`` parameter replaces the old one)."""
        if keep.shape != (self.n_voxels,):
            raise ValueError(
                f"prune_: keep must be [{self.n_voxels}] bool, got {tuple(keep.shape)}"
            )
        old_keys, old_emb = self.vertex_keys, self.embeddings.detach()
        self._set_cells(self.cells[keep])
        rows = torch.searchsorted(old_keys, self.vertex_keys)
        self.embeddings = nn.Parameter(old_emb[rows].clone())

    @torch.no_grad()
    def subdivide_(self) -> None:
        """Halve the voxel size: each voxel becomes its 8 children on the ``2R`` lattice and the
        children's vertex embeddings are the parent's trilinear interpolation there."""
        parents = self.cells
        parent_rows = self.voxel_vertices  # [V, 8]
        old_emb = self.embeddings.detach()
        corners = CORNERS.to(parents.device)
        children = (2 * parents[:, None, :] + corners).reshape(-1, 3)  # [8V, 3]
        parent_of_child = torch.arange(parents.shape[0], device=parents.device).repeat_interleave(8)
        self.resolution = self.resolution * 2
        self._set_cells(children)
        # One (child voxel, corner) occurrence per new vertex; any parent containing the vertex
        # gives the same value (parents agree on shared faces).
        v = self.voxel_vertices.reshape(-1)  # [8 * 8V]
        first_use = torch.full(
            (self.vertex_keys.shape[0],), v.shape[0], dtype=torch.long, device=v.device
        )
        first_use.scatter_reduce_(0, v, torch.arange(v.shape[0], device=v.device), reduce="amin")
        child_idx, corner_idx = first_use // 8, first_use % 8
        parent = parent_of_child[child_idx]
        fine = self.cells[child_idx] + corners[corner_idx]  # fine vertex lattice coords
        local = (fine - 2 * parents[parent]).to(old_emb.dtype) / 2.0  # in {0, 0.5, 1}^3
        w = trilinear_weights(local)  # [P, 8]
        new_emb = (old_emb[parent_rows[parent]] * w[..., None]).sum(dim=-2)
        self.embeddings = nn.Parameter(new_emb)

    def sample_points(self, points_per_axis: int) -> Tensor:
        """``[V, p^3, 3]`` fixed points in every voxel: centres of a ``p^3`` sub-grid."""
        p = points_per_axis
        u = (torch.arange(p, device=self.cells.device, dtype=self.aabb.dtype) + 0.5) / p
        sub = torch.stack(torch.meshgrid(u, u, u, indexing="ij"), dim=-1).reshape(-1, 3)
        lo, _ = self.voxel_bounds()
        return lo[:, None, :] + sub[None] * self.voxel_size


__all__ = [
    "CORNERS",
    "SparseVoxels",
    "first_last_hit",
    "points_to_cells",
    "ray_box_intervals_reference",
    "ray_lattice_segments",
    "trilinear_weights",
]
