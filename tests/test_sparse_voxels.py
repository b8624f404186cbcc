"""Sparse voxels: lookup, vertex sharing, interpolation, ray-voxel intersection, pruning and
subdivision, each against a brute-force reference."""

from __future__ import annotations

import torch

from nvsbench.methods.encodings.sparse_voxels import (
    SparseVoxels,
    ray_box_intervals_reference,
    ray_lattice_segments,
)
from nvsbench.methods.rays import Rays
from nvsbench.scenes.cameras import ray_aabb

AABB = torch.tensor([[-1.0, -0.5, -1.0], [1.0, 1.5, 0.5]])  # not a cube, not centred


def _random_voxels(res=6, frac=0.3, seed=0, embed_dim=4) -> SparseVoxels:
    g = torch.Generator().manual_seed(seed)
    sv = SparseVoxels(AABB, res, embed_dim, init_std=1.0, generator=g)
    keep = torch.rand(sv.n_voxels, generator=g) < frac
    sv.prune_(keep)
    return sv


def _points(n, seed=1, margin=0.2):
    g = torch.Generator().manual_seed(seed)
    lo, hi = AABB[0] - margin, AABB[1] + margin
    return lo + (hi - lo) * torch.rand(n, 3, generator=g)


def _rays(n, seed=2):
    g = torch.Generator().manual_seed(seed)
    centre = AABB.mean(0)
    dirs = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    origins = centre - 3.0 * dirs + 0.6 * torch.randn(n, 3, generator=g)
    near, far, _ = ray_aabb(origins, dirs, AABB)
    return Rays(origins, dirs), near, far


def test_vertices_are_shared_between_neighbours():
    sv = SparseVoxels(AABB, 3, 2)
    assert sv.n_voxels == 27 and sv.embeddings.shape == (4**3, 2)
    sv = SparseVoxels(AABB, 4, 2, cells=torch.tensor([[0, 0, 0], [1, 0, 0]]))
    assert sv.embeddings.shape[0] == 12  # two cubes sharing a face: 8 + 8 - 4
    assert (sv.index_volume >= 0).sum() == 2


def test_lookup_matches_brute_force():
    sv = _random_voxels()
    x = _points(3000)
    vid, frac = sv.lookup(x)
    assert torch.equal(vid, sv.lookup_reference(x))
    inside = vid >= 0
    lo, _ = sv.voxel_bounds()
    assert torch.allclose(lo[vid[inside]] + frac[inside] * sv.voxel_size, x[inside], atol=1e-5)
    assert torch.equal(sv.occupied(x.reshape(30, 100, 3)), inside.reshape(30, 100))


def test_interpolation_matches_reference_and_is_continuous():
    sv = _random_voxels().double()
    x = _points(200).double()
    emb, occ = sv(x)
    assert torch.allclose(emb, sv.interpolate_reference(x), atol=1e-12)
    assert bool((emb[~occ] == 0).all())
    # Two fully occupied neighbours agree on their shared face.
    sv = SparseVoxels(AABB, 4, 3, init_std=1.0).double()
    face_x = AABB[0, 0] + 2 * (AABB[1, 0] - AABB[0, 0]) / 4
    p = torch.tensor([[face_x, 0.3, -0.2]], dtype=torch.float64)
    eps = torch.tensor([[1e-9, 0.0, 0.0]], dtype=torch.float64)
    a, _ = sv(p - eps)
    b, _ = sv(p + eps)
    assert torch.allclose(a, b, atol=1e-7)


def test_ray_voxel_intersection_matches_brute_force():
    sv = _random_voxels(res=7, frac=0.25)
    rays, near, far = _rays(400)
    # first / last hit
    n_fast, f_fast = sv.ray_bounds(rays, near, far)
    n_ref, f_ref = sv.ray_bounds_reference(rays, near, far)
    assert torch.allclose(n_fast, n_ref, atol=1e-5) and torch.allclose(f_fast, f_ref, atol=1e-5)
    # the set of voxels crossed, and the length inside each
    t0, t1, vid = sv.ray_segments(rays, near, far)
    lo, hi = sv.voxel_bounds()
    t_in, t_out, hit = ray_box_intervals_reference(rays, near, far, lo, hi)
    length = torch.zeros(len(rays), sv.n_voxels)
    rows = torch.arange(len(rays))[:, None].expand_as(vid)
    ok = vid >= 0
    length.index_put_((rows[ok], vid[ok]), (t1 - t0)[ok], accumulate=True)
    ref_len = torch.where(hit, t_out - t_in, torch.zeros_like(t_in))
    assert torch.allclose(length, ref_len, atol=1e-5)
    assert bool(hit.any()) and bool((~hit.any(1)).any())  # hits and misses both tested


def test_lattice_segments_cover_the_interval_in_order():
    rays, near, far = _rays(100, seed=5)
    t0, t1, _, valid = ray_lattice_segments(rays, near, far, AABB, (3, 5, 4))
    assert bool((t1 >= t0).all()) and bool((t0[:, 1:] >= t0[:, :-1]).all())
    total = torch.where(valid, t1 - t0, torch.zeros_like(t0)).sum(1)
    assert torch.allclose(total, far - near, atol=1e-5)


def test_axis_parallel_rays():
    sv = SparseVoxels(AABB, 4, 2, cells=torch.tensor([[1, 2, 3]]))
    lo, hi = sv.voxel_bounds()
    centre = (lo + hi) / 2
    o = centre[0] - torch.tensor([[5.0, 0.0, 0.0]])
    rays = Rays(o, torch.tensor([[1.0, 0.0, 0.0]]))
    near, far, _ = ray_aabb(rays.origins, rays.directions, AABB)
    n, f = sv.ray_bounds(rays, near, far)
    assert torch.allclose(n, o[:, 0].neg() + lo[0, 0], atol=1e-5)
    assert torch.allclose(f - n, hi[0, 0:1] - lo[0, 0:1], atol=1e-5)


def test_prune_keeps_embeddings_of_kept_voxels():
    sv = _random_voxels(res=5, frac=1.0)
    x = _points(2000, margin=0.0)
    before, _ = sv(x)
    keep = torch.zeros(sv.n_voxels, dtype=torch.bool)
    keep[::3] = True
    sv.prune_(keep)
    after, occ = sv(x)
    assert sv.n_voxels == int(keep.sum())
    assert torch.allclose(after[occ], before[occ], atol=1e-6)
    assert bool((after[~occ] == 0).all())


def test_subdivision_leaves_the_field_unchanged():
    sv = _random_voxels(res=4, frac=0.4).double()
    v0 = sv.n_voxels
    x = _points(3000, margin=0.0).double()
    before, occ_before = sv(x)
    sv.subdivide_()
    assert sv.n_voxels == 8 * v0 and int(sv.resolution[0]) == 8
    after, occ_after = sv(x)
    assert torch.equal(occ_before, occ_after)
    assert torch.allclose(after, before, atol=1e-12)
    sv.subdivide_()  # twice
    again, _ = sv(x)
    assert torch.allclose(again, before, atol=1e-12)
    assert torch.allclose(sv(x)[0], sv.interpolate_reference(x), atol=1e-12)
