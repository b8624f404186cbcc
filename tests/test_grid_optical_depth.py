"""Exact optical depth of trilinear non-negative grids: vs Simpson, gradcheck, inversion."""

import pytest
import torch
from grid_reference import (
    DenseGridOpticalDepth,
    grid_optical_depth,
    grid_sigma,
    invert_grid_optical_depth,
    simpson_optical_depth,
    voxel_crossings,
    whole_structure,
)

from nvsbench.methods.numerics import interpolation
from nvsbench.methods.rays import Rays
from nvsbench.scenes.cameras import ray_aabb

AABB = torch.tensor([[-1.0, -0.8, -1.2], [1.0, 1.1, 0.9]], dtype=torch.float64)


def random_rays(n, seed, towards_box=True):
    g = torch.Generator().manual_seed(seed)
    o = torch.randn(n, 3, dtype=torch.float64, generator=g)
    o = 3.0 * o / o.norm(dim=-1, keepdim=True)
    target = 0.6 * (torch.rand(n, 3, dtype=torch.float64, generator=g) - 0.5)
    d = target - o if towards_box else torch.randn(n, 3, dtype=torch.float64, generator=g)
    return Rays(o, d / d.norm(dim=-1, keepdim=True))


def random_vertex_sigma(res, seed, floor=0.0):
    g = torch.Generator().manual_seed(seed)
    return floor + 2.0 * torch.rand(*res, dtype=torch.float64, generator=g)


@pytest.mark.parametrize("res", [(2, 2, 2), (4, 5, 3), (7, 7, 7)])
def test_exact_matches_simpson(res):
    rays = random_rays(4, seed=sum(res))
    v = random_vertex_sigma(res, seed=1)
    near, far, hit = ray_aabb(rays.origins, rays.directions, AABB)
    assert hit.all()
    # queries before, inside and after the box
    frac = torch.tensor([0.0, 0.3, 0.77, 1.0], dtype=torch.float64)
    t = torch.cat(
        [0.5 * near[:, None], near[:, None] + (far - near)[:, None] * frac, far[:, None] + 0.5],
        dim=1,
    )
    exact = grid_optical_depth(v, AABB, rays, t)
    ref = simpson_optical_depth(v, AABB, rays, t, n_points=20001)
    assert torch.allclose(exact, ref, rtol=1e-6, atol=1e-9), (exact - ref).abs().max()
    assert (exact[:, 0] == 0).all()  # nothing in front of the box
    assert (exact[:, -1] - exact[:, -2]).abs().max() < 1e-12  # nothing behind it
    assert (exact[:, 1:] >= exact[:, :-1] - 1e-12).all()


def test_axis_parallel_rays_and_origin_inside_box():
    o = torch.tensor([[-3.0, 0.1, 0.2], [0.05, -0.1, 0.3]], dtype=torch.float64)
    d = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]], dtype=torch.float64)
    rays = Rays(o, d)
    v = random_vertex_sigma((5, 4, 6), seed=2)
    t = torch.tensor([[2.5, 3.7], [0.4, 0.9]], dtype=torch.float64)
    exact = grid_optical_depth(v, AABB, rays, t)
    ref = simpson_optical_depth(v, AABB, rays, t, n_points=20001)
    assert torch.allclose(exact, ref, rtol=1e-6, atol=1e-9)


def test_crossing_count_bound():
    rays = random_rays(3, seed=5)
    s = voxel_crossings(rays, AABB, (4, 5, 6))
    assert s.shape == (3, 4 + 5 + 6 + 1)
    assert (s[:, 1:] >= s[:, :-1]).all() and (s >= 0).all()


def test_gradcheck_vertices_and_t():
    rays = random_rays(2, seed=7)
    near, far, _ = ray_aabb(rays.origins, rays.directions, AABB)
    v = random_vertex_sigma((3, 3, 4), seed=3).requires_grad_(True)
    frac = torch.tensor([0.21, 0.64], dtype=torch.float64)
    t = (near[:, None] + (far - near)[:, None] * frac).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda vv, tt: grid_optical_depth(vv, AABB, rays, tt), (v, t))


def test_dlambda_dt_is_sigma():
    rays = random_rays(3, seed=8)
    near, far, _ = ray_aabb(rays.origins, rays.directions, AABB)
    v = random_vertex_sigma((5, 5, 5), seed=4)
    t = (0.5 * (near + far))[:, None].clone().requires_grad_(True)
    grid_optical_depth(v, AABB, rays, t).sum().backward()
    sigma = grid_sigma(v, AABB, rays.at(t.detach()))
    assert torch.allclose(t.grad, sigma, rtol=1e-10)


@pytest.mark.parametrize("floor", [0.05, 0.0])
def test_invert_roundtrip(floor):
    rays = random_rays(16, seed=9)
    near, far, _ = ray_aabb(rays.origins, rays.directions, AABB)
    v = random_vertex_sigma((6, 7, 5), seed=5, floor=floor)
    g = torch.Generator().manual_seed(0)
    t = near[:, None] + (far - near)[:, None] * torch.rand(16, 9, dtype=torch.float64, generator=g)
    lam = grid_optical_depth(v, AABB, rays, t)
    back = invert_grid_optical_depth(v, AABB, rays, lam, near, far)  # Λ(near) = 0 here
    # Λ(back) == τ always; back == t where σ > 0 (with floor > 0 it is everywhere in the box)
    assert torch.allclose(grid_optical_depth(v, AABB, rays, back), lam, atol=1e-10)
    if floor > 0:
        assert torch.allclose(back, t, atol=1e-8)


def test_invert_measures_tau_from_near():
    rays = random_rays(8, seed=12)
    near, far, _ = ray_aabb(rays.origins, rays.directions, AABB)
    mid = 0.5 * (near + far)  # a near bound inside the box, where Λ(near) > 0
    v = random_vertex_sigma((5, 6, 7), seed=8, floor=0.1)
    t = mid[:, None] + (far - mid)[:, None] * torch.tensor([0.1, 0.5, 0.9], dtype=torch.float64)
    lam_mid = grid_optical_depth(v, AABB, rays, mid[:, None])
    assert (lam_mid > 0).all()
    tau = grid_optical_depth(v, AABB, rays, t) - lam_mid
    back = invert_grid_optical_depth(v, AABB, rays, tau, mid, far)
    assert torch.allclose(back, t, atol=1e-8)


def test_invert_clamps_to_near_far():
    rays = random_rays(3, seed=10)
    near, far, _ = ray_aabb(rays.origins, rays.directions, AABB)
    v = random_vertex_sigma((4, 4, 4), seed=6, floor=0.1)
    total = grid_optical_depth(v, AABB, rays, far[:, None])  # Λ(near) = 0: near is the entry
    tau = torch.cat([torch.zeros(3, 1, dtype=torch.float64), total + 1.0], dim=1)
    back = invert_grid_optical_depth(v, AABB, rays, tau, near, far)
    assert torch.allclose(back[:, 0], near) and torch.allclose(back[:, 1], far)


def test_float32_agrees_with_float64():
    rays = random_rays(8, seed=11)
    near, far, _ = ray_aabb(rays.origins, rays.directions, AABB)
    v = random_vertex_sigma((9, 9, 9), seed=7)
    t = near[:, None] + (far - near)[:, None] * torch.linspace(0, 1, 5, dtype=torch.float64)
    e64 = grid_optical_depth(v, AABB, rays, t)
    r32 = Rays(rays.origins.float(), rays.directions.float())
    e32 = grid_optical_depth(v.float(), AABB.float(), r32, t.float())
    assert torch.allclose(e32.double(), e64, rtol=1e-5, atol=1e-5)


def test_shape_errors():
    rays = random_rays(2, seed=0)
    v = random_vertex_sigma((3, 3, 3), seed=0)
    with pytest.raises(ValueError, match="t must be"):
        grid_optical_depth(v, AABB, rays, torch.zeros(3, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match="vertex_sigma"):
        grid_optical_depth(v[None], AABB, rays, torch.zeros(2, 2, dtype=torch.float64))


def zeroed_blocks(v):
    """``v`` with most of the grid set to exactly 0 (clamped, not masked): two live blocks."""
    z = torch.zeros_like(v)
    z[1:4, 2:5, 1:4] = v[1:4, 2:5, 1:4]
    z[6:8, 0:3, 5:8] = v[6:8, 0:3, 5:8]
    return z


def test_sparse_equals_dense_on_a_mostly_empty_grid():
    """Only voxels with a non-zero corner are kept; Λ, its gradient (at positive vertices) and
    the inverse must equal the dense reference that integrates every crossing segment."""
    from nvsbench.methods.fields.grid_optical_depth import GridOpticalDepth
    from nvsbench.methods.fields.grid_segments import nonzero_voxels

    rays = random_rays(64, seed=21)
    near, far, hit = ray_aabb(rays.origins, rays.directions, AABB)
    assert hit.all()
    v = zeroed_blocks(random_vertex_sigma((9, 9, 9), seed=3, floor=0.05))
    assert 0.02 < float(nonzero_voxels(v).float().mean()) < 0.3
    g = torch.Generator().manual_seed(4)
    t = near[:, None] + (far - near)[:, None] * torch.rand(64, 11, dtype=torch.float64, generator=g)
    t = torch.cat([torch.zeros(64, 1, dtype=torch.float64), t, far[:, None] + 0.5], dim=1)
    vs, vd = v.clone().requires_grad_(), v.clone().requires_grad_()
    sparse, dense = GridOpticalDepth(vs, AABB, rays), DenseGridOpticalDepth(vd, AABB, rays)
    assert sparse._built.start.shape[1] < 0.6 * dense.segments  # the structure shrank
    lam = sparse(t)
    torch.testing.assert_close(lam, dense(t), rtol=1e-12, atol=1e-12)
    end = lam.detach()[:, -1]
    assert float(end.max()) > 0 and float(end.min()) == 0  # some rays miss both
    w = torch.rand(lam.shape, dtype=torch.float64, generator=g)
    (gs,) = torch.autograd.grad((w * lam).sum(), vs)
    (gd,) = torch.autograd.grad((w * dense(t)).sum(), vd)
    live = v > 0
    torch.testing.assert_close(gs[live], gd[live], rtol=1e-10, atol=1e-12)
    assert bool((gs[~nonzero_voxels_vertices(v)] == 0).all())
    # inverse: Λ(t') = τ on both, and the same t' (the smallest one on flat stretches). Each
    # inverts its own Λ(t): on a flat stretch τ equals a cumulative sum exactly, and the two
    # sums (cubics integrated in closed form, or by Gauss–Legendre) differ by rounding, which
    # would move a level on the plateau's edge from one end of the plateau to the other.
    tau = (lam - sparse(near[:, None])).detach()[:, 1:-1]
    tau_d = (dense(t) - dense(near[:, None])).detach()[:, 1:-1]
    back_s, back_d = sparse.invert(tau, near, far), dense.invert(tau_d, near, far)
    torch.testing.assert_close(back_s, back_d, rtol=0, atol=1e-9)
    torch.testing.assert_close(sparse(back_s) - sparse(near[:, None]), tau, rtol=0, atol=1e-9)


def dense_list_segments(v, aabb, rays):
    """Reference for the sparse build: every ray's sorted list of all plane crossings
    (:func:`voxel_crossings`), the midpoint test on every segment between consecutive ones,
    and the kept segments in order, as plain Python lists per ray."""
    from nvsbench.methods.fields.grid_segments import nonzero_voxels

    s = voxel_crossings(rays, aabb, v.shape)
    occupied = nonzero_voxels(v)
    lo, ext = aabb[0], aabb[1] - aabb[0]
    out = []
    for i in range(s.shape[0]):
        o_u, d_u = (rays.origins[i] - lo) / ext, rays.directions[i] / ext
        kept = []
        for a, b in zip(s[i, :-1].tolist(), s[i, 1:].tolist(), strict=True):
            mid = torch.tensor(0.5 * (a + b), dtype=s.dtype)
            u = torch.addcmul(o_u, mid, d_u)
            if not b > a or not bool(((u >= 0) & (u <= 1)).all()):
                continue
            r = torch.tensor(v.shape)
            idx = (u * (r - 1)).floor().clamp(min=torch.zeros(3), max=r - 2).long()
            if occupied[tuple(idx.tolist())]:
                kept.append((a, b))
        out.append(kept)
    return out


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sparse_build_keeps_the_dense_lists_segments(dtype):
    """The sparse build selects a ray's crossings near the box, sorts them within the ray (by
    one radix sort of (ray, bits of t) keys in float32) and keeps the segments a midpoint test
    passes. It must keep exactly the segments of the full sorted list, with the same ends, in
    the same order: rays through the box, rays from inside it, axis-parallel rays, rays along
    a grid plane, rays that miss it, on a grid with empty blocks."""
    from nvsbench.methods.fields.grid_optical_depth import GridOpticalDepth

    aabb = AABB.to(dtype)
    r = random_rays(40, seed=31)
    o = torch.cat(
        [
            r.origins,
            torch.tensor(
                [
                    [-3.0, 0.1, 0.2],
                    [0.05, -0.1, 0.3],
                    [0.2, 0.3, -0.4],
                    [-3.0, -0.8, 0.0],
                    [-3.0, 5.0, 0.0],
                ],
                dtype=torch.float64,
            ),
        ]
    )
    d = torch.cat(
        [
            r.directions,
            torch.tensor(
                [
                    [1.0, 0.0, 0.0],
                    [0.0, 0.6, 0.8],
                    [-0.48, 0.6, 0.64],
                    [1.0, 0.0, 0.0],
                    [1.0, 0.0, 0.0],
                ],
                dtype=torch.float64,
            ),
        ]
    )
    rays = Rays(o.to(dtype), d.to(dtype))
    v = zeroed_blocks(random_vertex_sigma((9, 9, 9), seed=3, floor=0.05)).to(dtype)
    ref = dense_list_segments(v, aabb, rays)
    start, end, _, _ = whole_structure(GridOpticalDepth(v, aabb, rays))
    assert sum(map(len, ref)) > 100 and min(map(len, ref)) == 0  # kept ones, and empty rays
    for i, kept in enumerate(ref):
        starts, ends = start[i, 1 : 1 + len(kept)], end[i, 1 : 1 + len(kept)]
        assert starts.tolist() == [a for a, _ in kept] and ends.tolist() == [b for _, b in kept]
        # padding after them: zero-length segments at the ray's last crossing
        pad = start[i, 1 + len(kept) :]
        assert bool((pad == end[i, 1 + len(kept) :]).all())
    assert start.shape[1] == 1 + max(map(len, ref))


def test_key_sort_by_ray_matches_a_stable_sort():
    """float32 t sorted by ray, then t, by int64 (ray, bits) keys, -0.0 included, equals the
    comparison sort used for other dtypes, rays included (the input is not grouped by ray)."""
    from nvsbench.methods.numerics.numpy_route import sort_by_ray as _sort_by_ray

    g = torch.Generator().manual_seed(1)
    ray = torch.randint(0, 50, (2000,), generator=g)
    t = torch.rand(2000, generator=g) * 7.0
    t[::97] = 0.0
    t[5::101] = -0.0
    t[7::13] = t[8::13][: t[7::13].shape[0]]  # ties
    fast_t, fast_ray = _sort_by_ray(t, ray)
    slow_t, slow_ray = _sort_by_ray(t.double(), ray)
    assert torch.equal(fast_t.double(), slow_t) and torch.equal(fast_ray, slow_ray)
    assert torch.equal(fast_ray, torch.sort(ray).values)
    same = fast_ray[1:] == fast_ray[:-1]
    assert bool((fast_t[1:][same] >= fast_t[:-1][same]).all())


def test_block_mask_is_the_dilated_occupancy_per_block():
    """A block is marked when a voxel in it, or next to it (26 neighbours), is occupied; the
    last block along an axis may be thinner."""
    from nvsbench.methods.fields.grid_segments import block_mask

    g = torch.Generator().manual_seed(4)
    occ = torch.rand(13, 9, 17, generator=g) > 0.985
    got = block_mask(occ, 4)
    assert got.shape == (4, 3, 5)
    for bx in range(4):
        for by in range(3):
            for bz in range(5):
                x0, y0, z0 = 4 * bx - 1, 4 * by - 1, 4 * bz - 1
                near = occ[max(x0, 0) : x0 + 6, max(y0, 0) : y0 + 6, max(z0, 0) : z0 + 6]
                want = bool(near.any())
                assert bool(got[bx, by, bz]) == want
    assert 0 < int(got.sum()) < got.numel()


def grazing_rays(dtype):
    """Rays that run along block planes or a hair off them, through grid vertices (ties of
    three axes' crossings) and from inside the box, on the cube [0, 1]³ with 33 vertices per
    axis (block planes every 8 voxels at multiples of 0.25)."""
    o, d = [], []
    for off in (0.0, 1e-7, -1e-7, 3e-6):
        for plane in (0.25, 0.5, 0.75):
            o.append([-1.0, plane + off, 0.3]), d.append([1.0, 0.0, 0.0])
            o.append([-1.0, 0.3 + off, plane]), d.append([0.8, 0.0, 0.6])
            o.append([plane + off, -1.0, -1.0]), d.append([0.0, 0.6, 0.8])
    for k in (1, 2, 3):
        o.append([-0.5, -0.5, -0.5]), d.append([1.0, 1.0, 1.0])  # through every diagonal vertex
        o.append([0.25 * k, 0.25 * k, 0.25 * k]), d.append([0.48, -0.6, 0.64])  # from a vertex
        o.append([0.5, 0.5, 0.5]), d.append([k, -1.0, 2.0])  # from inside
    o, d = torch.tensor(o, dtype=torch.float64), torch.tensor(d, dtype=torch.float64)
    return Rays(o.to(dtype), (d / d.norm(dim=-1, keepdim=True)).to(dtype))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("block", [2, 8, 64])
def test_block_pass_keeps_every_segment_of_a_sparse_grid(dtype, block, monkeypatch):
    """The first pass over block planes restricts the candidates to each ray's stretch through
    marked blocks. On a grid with scattered occupied voxels (many blocks empty, many rays
    through none) it must keep exactly the dense list's segments, for rays grazing block
    planes, through vertices and from inside; and the block size changes nothing."""
    from nvsbench.methods.fields import grid_optical_depth as G
    from nvsbench.methods.fields import grid_segments

    monkeypatch.setattr(grid_segments, "BLOCK", block)
    aabb = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], dtype=dtype)
    g = torch.Generator().manual_seed(9)
    v = torch.zeros(33, 33, 33, dtype=torch.float64)
    live = torch.rand(33, 33, 33, generator=g) > 0.997
    v[live] = 0.5 + torch.rand(int(live.sum()), generator=g, dtype=torch.float64)
    v[8, 8:17, 16] = 1.0  # a rod along a block edge
    v = v.to(dtype)
    r = random_rays(60, seed=41)
    centred = Rays(0.5 + r.origins / 3.0, r.directions)
    rays = grazing_rays(dtype)
    rays = Rays(
        torch.cat([centred.origins.to(dtype), rays.origins]),
        torch.cat([centred.directions.to(dtype), rays.directions]),
    )
    ref = dense_list_segments(v, aabb, rays)
    start, end, _, _ = whole_structure(G.GridOpticalDepth(v, aabb, rays))
    assert sum(map(len, ref)) > 50 and sum(len(k) == 0 for k in ref) > 10
    for i, kept in enumerate(ref):
        starts, ends = start[i, 1 : 1 + len(kept)], end[i, 1 : 1 + len(kept)]
        assert starts.tolist() == [a for a, _ in kept] and ends.tolist() == [b for _, b in kept]
    assert start.shape[1] == 1 + max(map(len, ref))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_numpy_route_of_the_build_is_the_torch_route_to_the_bit(dtype, monkeypatch):
    """On the CPU the candidates' selection, sort and midpoint tests and the cubics run on
    numpy views (``interpolation.on_numpy``); elsewhere on tensors. On a sparse grid with
    rays grazing block planes, through vertices, from inside the box and missing it, both
    routes must give the same structure (starts, ends, Λ, cubics, rows), Λ's gradient and
    inverse, to the bit."""
    from nvsbench.methods.fields import grid_optical_depth as G

    aabb = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], dtype=dtype)
    g = torch.Generator().manual_seed(12)
    v = torch.zeros(33, 33, 33, dtype=torch.float64)
    live = torch.rand(33, 33, 33, generator=g) > 0.98
    v[live] = 0.5 + torch.rand(int(live.sum()), generator=g, dtype=torch.float64)
    v[8, 8:17, 16] = 1.0
    v = v.to(dtype)
    r = random_rays(80, seed=43)
    far_rays = random_rays(20, seed=44, towards_box=False)
    grazing = grazing_rays(dtype)
    rays = Rays(
        torch.cat([0.5 + r.origins.to(dtype) / 3.0, far_rays.origins.to(dtype), grazing.origins]),
        torch.cat([r.directions.to(dtype), far_rays.directions.to(dtype), grazing.directions]),
    )
    near, far, _ = ray_aabb(rays.origins, rays.directions, aabb)
    near = near.clamp_min(0.0)
    far = torch.maximum(far, near + 0.5)
    out = []
    for numpy_route in (True, False):
        monkeypatch.setattr(interpolation, "on_numpy", lambda x, on=numpy_route: on)
        vv = v.clone().requires_grad_()
        od = G.GridOpticalDepth(vv, aabb, rays)
        t = near[:, None] + (far - near)[:, None] * torch.linspace(0, 1, 9, dtype=dtype)
        lam = od(t)
        (grad,) = torch.autograd.grad(lam.sum(), vv)
        tau = (od(far[:, None]) - od(near[:, None])).detach() * torch.tensor(
            [0.2, 0.7], dtype=dtype
        )
        b = od._built
        out.append(
            (
                b.start,
                b.end,
                b.cum.detach(),
                b.coef.coef.detach(),
                b.coef.slot,
                b.rows,
                b.last,
                lam.detach(),
                grad,
                od.invert(tau, near, far),
            )
        )
    assert out[0][5] is not None and 20 < out[0][5].numel() < len(rays)  # some rays empty
    for a, b in zip(*out, strict=True):
        assert a.dtype == b.dtype and torch.equal(a, b)


def nonzero_voxels_vertices(v):
    """Vertices that are a corner of some voxel with a non-zero corner."""
    from nvsbench.methods.encodings.vertex_mask import vertex_mask_from_voxels
    from nvsbench.methods.fields.grid_segments import nonzero_voxels

    return vertex_mask_from_voxels(nonzero_voxels(v))


def test_sparse_gradcheck_on_a_zeroed_grid():
    """The sparse structure is differentiable where it keeps voxels (all vertex values of the
    kept voxels perturbed; the zero ones stay 0, as a ReLU or a mask keeps them)."""
    from nvsbench.methods.fields.grid_optical_depth import GridOpticalDepth

    rays = random_rays(5, seed=22)
    near, far, _ = ray_aabb(rays.origins, rays.directions, AABB)
    base = zeroed_blocks(random_vertex_sigma((9, 9, 9), seed=5, floor=0.05))
    live = base > 0
    t = near[:, None] + (far - near)[:, None] * torch.linspace(0.1, 1.0, 5, dtype=torch.float64)

    def lam(values):
        v = torch.zeros_like(base).index_put((live.nonzero(as_tuple=True)), values)
        return GridOpticalDepth(v, AABB, rays)(t)

    assert torch.autograd.gradcheck(lam, (base[live].clone().requires_grad_(),))


def test_segment_cubics_are_the_trilinear_density_along_the_segment():
    """Each kept segment's cubic equals σ = trilinear(v) at points along it (float64), its
    closed-form σ answers the structure's density(t) (0 between kept segments), and σ is the
    t-derivative of Λ there."""
    from nvsbench.methods.fields.grid_optical_depth import GridOpticalDepth

    rays = random_rays(32, seed=23)
    near, far, _ = ray_aabb(rays.origins, rays.directions, AABB)
    v = zeroed_blocks(random_vertex_sigma((9, 9, 9), seed=6, floor=0.05))
    g = GridOpticalDepth(v, AABB, rays)
    start, end, _, coef = whole_structure(g)
    rows, cols = (end > start).nonzero(as_tuple=True)
    u = torch.tensor([0.0, 0.2, 0.5, 0.7, 1.0], dtype=torch.float64)
    t = start[rows, cols][:, None] + u * (end - start)[rows, cols][:, None]
    x = rays.origins[rows][:, None] + t[..., None] * rays.directions[rows][:, None]
    cubic = (coef[rows, cols][:, None, :] * u[:, None] ** torch.arange(4)).sum(-1)
    torch.testing.assert_close(cubic, grid_sigma(v, AABB, x), rtol=1e-12, atol=1e-12)
    # density(t) at arbitrary t: the field's σ, including 0 in skipped (empty) voxels
    ts = near[:, None] + (far - near)[:, None] * torch.linspace(0, 1, 41, dtype=torch.float64)
    xs = rays.origins[:, None] + ts[..., None] * rays.directions[:, None]
    ref = grid_sigma(v, AABB, xs)
    torch.testing.assert_close(g.density(ts), ref, rtol=1e-10, atol=1e-12)
    assert float((ref == 0).float().mean()) > 0.3 and float(ref.max()) > 0
    tt = ts[:, 1:-1].clone().requires_grad_()
    (dlam,) = torch.autograd.grad(g(tt).sum(), tt)
    torch.testing.assert_close(dlam, g.density(tt.detach()), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("numpy_route", [True, False])
def test_segment_cubic_gradient_is_autograds_to_the_bit(numpy_route, monkeypatch):
    """The segments' cubics from their 8 corner values have a hand-written backward: it
    passes gradcheck and equals, to the bit, autograd's gradient of the same interpolation
    written with tensor slices (float32 and float64), on numpy views (the CPU's route) and
    on tensors."""
    from nvsbench.methods.fields.grid_cubics import _CornerCubic

    monkeypatch.setattr(interpolation, "on_numpy", lambda x: numpy_route)

    def plain(v, xa, xs, ya, ys, za, zs):  # x, then y, then z, on [k, 8] slices
        diff = v[:, 4:] - v[:, :4]
        e0, e1 = v[:, :4] + diff * xa[:, None], diff * xs[:, None]
        a0, a1, d0, d1 = e0[:, :2], e1[:, :2], e0[:, 2:] - e0[:, :2], e1[:, 2:] - e1[:, :2]
        g0 = a0 + d0 * ya[:, None]
        g1 = a1 + d0 * ys[:, None] + d1 * ya[:, None]
        g2 = d1 * ys[:, None]
        h0, h1, h2 = g0[:, 1] - g0[:, 0], g1[:, 1] - g1[:, 0], g2[:, 1] - g2[:, 0]
        return torch.stack(
            [
                g0[:, 0] + h0 * za,
                g1[:, 0] + h0 * zs + h1 * za,
                g2[:, 0] + h1 * zs + h2 * za,
                h2 * zs,
            ],
            -1,
        )

    g = torch.Generator().manual_seed(31)
    for dtype in (torch.float32, torch.float64):
        for k in (1, 9, 5000):
            v = torch.rand(k, 8, generator=g, dtype=torch.float64).to(dtype)
            v[::3, :4] = 0.0  # a face of zeros
            coords = [torch.rand(k, generator=g, dtype=torch.float64).to(dtype) for _ in range(6)]
            grad = torch.randn(k, 4, generator=g, dtype=torch.float64).to(dtype)
            got, want = v.clone().requires_grad_(), v.clone().requires_grad_()
            out = _CornerCubic.apply(got, *coords)
            assert torch.equal(out, plain(want, *coords))
            (g_got,) = torch.autograd.grad(out, got, grad)
            (g_want,) = torch.autograd.grad(plain(want, *coords), want, grad)
            assert torch.equal(g_got, g_want), (dtype, k)
    v = torch.rand(4, 8, generator=g, dtype=torch.float64).requires_grad_(True)
    coords = [torch.rand(4, generator=g, dtype=torch.float64) for _ in range(6)]
    assert torch.autograd.gradcheck(lambda x: _CornerCubic.apply(x, *coords), (v,))


def test_newton_drops_converged_elements_without_changing_any():
    """The inverse's safeguarded Newton drops elements once they converge; every element must
    end exactly where a full-width loop (each element iterated until all have converged,
    converged ones frozen) puts it, in float32 and float64, flat stretches and all."""
    from nvsbench.methods.fields.grid_cubics import INVERT_MAX_ITERS, quartic_root

    for dtype, constant in ((torch.float32, False), (torch.float64, False), (torch.float32, True)):
        g = torch.Generator().manual_seed(2)
        n = (64, 9)
        c = torch.rand(4, *n, generator=g, dtype=torch.float64).to(dtype)
        c[1:, :, ::3] = 0.0  # constant σ: the first guess is exact
        if constant:  # all converge before the first step
            c[1:] = 0.0
        c[:, 5, :] = 0.0  # flat: σ ≡ 0, target 0
        length = 0.1 + torch.rand(*n, generator=g, dtype=torch.float64).to(dtype)
        s = tuple(ci * length for ci in c)
        p = (s[0], s[1] / 2, s[2] / 3, s[3] / 4)
        total = sum(p)
        target = total * torch.rand(*n, generator=g, dtype=torch.float64).to(dtype)
        u0 = (target / total.clamp_min(torch.finfo(dtype).tiny)).clamp(0.0, 1.0)
        tol = torch.clamp(1e-12 * target.abs().clamp_min(1.0), min=8 * torch.finfo(dtype).eps)
        # reference: the full-width loop
        u, lo, hi = u0.clone(), torch.zeros_like(u0), torch.ones_like(u0)
        for _ in range(INVERT_MAX_ITERS):
            f = u * (p[0] + u * (p[1] + u * (p[2] + u * p[3]))) - target
            done = f.abs() <= tol
            if bool(done.all()):
                break
            lo, hi = torch.where(f < 0, u, lo), torch.where(f > 0, u, hi)
            gr = s[0] + u * (s[1] + u * (s[2] + u * s[3]))
            newton = u - f / torch.where(gr > 0, gr, torch.ones_like(gr))
            ok = (gr > 0) & (newton > lo) & (newton < hi)
            u = torch.where(done, u, torch.where(ok, newton, 0.5 * (lo + hi)))
        fast = quartic_root(s, target, tol)
        assert fast.shape == u0.shape and torch.equal(fast, u)
        f = fast * (p[0] + fast * (p[1] + fast * (p[2] + fast * p[3]))) - target
        assert bool((f.abs() <= tol).all())


@pytest.mark.parametrize("halve", [False, True])
def test_newton_on_numpy_and_compacted_is_the_full_width_loop_to_the_bit(halve, monkeypatch):
    """The shared safeguarded Newton drops converged elements (``columns``) and, on the CPU,
    runs that loop on numpy views; the full-width loop (the Fourier field's) runs on tensors.
    All three must give the same u to the bit (float32 and float64; flat, constant and cubic
    σ, targets at and beyond the ends), with and without rtsafe's step halving."""
    from nvsbench.methods.fields.grid_cubics import INVERT_MAX_ITERS, _quartic
    from nvsbench.methods.numerics.newton import safeguarded_newton

    g = torch.Generator().manual_seed(17)
    for dtype in (torch.float32, torch.float64):
        n = 5000
        c = torch.rand(4, n, generator=g, dtype=torch.float64).to(dtype)
        c[1:, ::4] = 0.0  # constant σ
        c[:, 1::7] = 0.0  # σ ≡ 0
        c[0, 2::5] = 0.0  # σ = 0 at the start: Newton's slope is 0 there
        s = tuple(ci * (0.01 + torch.rand(n, generator=g, dtype=dtype)) for ci in c)
        p = (s[0], s[1] / 2, s[2] / 3, s[3] / 4)
        total = p[0] + p[1] + p[2] + p[3]
        target = total * (torch.rand(n, generator=g, dtype=torch.float64).to(dtype) * 1.2 - 0.1)
        target[::11] = 0.0
        u0 = (target / total.clamp_min(torch.finfo(dtype).tiny)).clamp(0.0, 1.0)
        tol = torch.clamp(1e-12 * target.abs().clamp_min(1.0), min=8 * torch.finfo(dtype).eps)
        cols = (*p, *s, target)
        lo, hi = torch.zeros_like(u0), torch.ones_like(u0)
        kw = dict(max_iters=INVERT_MAX_ITERS, halve=halve)
        out = []
        for numpy_route in (True, False):
            monkeypatch.setattr(interpolation, "on_numpy", lambda x, on=numpy_route: on)
            out.append(safeguarded_newton(_quartic, u0, lo, hi, tol, columns=cols, **kw))
        full = safeguarded_newton(lambda u, c=cols: _quartic(u, *c), u0, lo, hi, tol, **kw)
        assert torch.equal(out[0], out[1]) and torch.equal(out[0], full), dtype
        assert float((out[0] != u0).float().mean()) > 0.3  # it iterated


def rays_some_missing(n_hit, n_any, seeds, dtype):
    """``n_hit`` rays towards the box and ``n_any`` in random directions (some miss it), in
    ``dtype``, with the box ``aabb`` and their bounds ``near`` (≥ 0) and ``far`` (a stretch of
    at least 0.5 for the rays that miss the box too)."""
    r1, r2 = random_rays(n_hit, seed=seeds[0]), random_rays(n_any, seed=seeds[1], towards_box=False)
    rays = Rays(
        torch.cat([r1.origins, r2.origins]).to(dtype),
        torch.cat([r1.directions, r2.directions]).to(dtype),
    )
    aabb = AABB.to(dtype)
    near, far, _ = ray_aabb(rays.origins, rays.directions, aabb)
    near = near.clamp_min(0.0)
    return rays, aabb, near, torch.maximum(far, near + 0.5)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rays_without_density_are_filled_in_to_the_bit(dtype):
    """Rays that cross no voxel with a non-zero corner get no row and are not queried (their Λ
    and σ are 0, the inverse gives near, or far where τ > 0): Λ, σ, Λ with σ, the inverse,
    Λ's gradient and the structure spread to every ray must equal, to the bit, what a row for
    every ray gives, at t before the origin, in the box, on segment ends and past it; and on a
    grid of zeros, where no ray has density."""
    from nvsbench.methods.fields.grid_optical_depth import GridOpticalDepth

    rays, aabb, near, far = rays_some_missing(40, 24, (33, 34), dtype)
    base = zeroed_blocks(random_vertex_sigma((9, 9, 9), seed=9, floor=0.05)).to(dtype)
    for grid in (base, torch.zeros_like(base)):
        out = []
        for skip in (True, False):
            v = grid.clone().requires_grad_()
            od = GridOpticalDepth(v, aabb, rays, skip_empty_rays=skip)
            if skip:
                live = od.live()
                assert live is not None and live.idx.numel() < len(rays)
                assert live.idx.numel() > (10 if grid.any() else -1)
                assert live.start.shape[0] == live.idx.numel()  # rows for those rays only
            else:
                assert od.live() is None  # a row for every ray, every ray queried
            frac = torch.linspace(-0.2, 1.2, 15, dtype=dtype)
            t = near[:, None] + (far - near)[:, None] * frac
            start, end, cum, coef = whole_structure(od)
            t = torch.cat([t, -t[:, :2], start[:, :3], end[:, :3]], dim=1)
            lam = od(t)
            lam2, sigma2 = od.with_density(t)
            sigma = od.density(t)
            w = torch.rand(lam.shape, generator=torch.Generator().manual_seed(3), dtype=dtype)
            (grad,) = torch.autograd.grad((w * lam).sum() + (w * lam2).sum(), v)
            total = (od(far[:, None]) - od(near[:, None])).detach()
            levels = torch.tensor([0.0, 0.1, 0.5, 0.999, 1.0, 1.5], dtype=dtype)
            tau = total * levels
            tau[:, -1] = tau[:, -1] + 0.25  # beyond the ray's total: far
            back = od.invert(tau, near, far)
            whole = (start, end, cum.detach(), coef.detach())
            out.append((lam.detach(), lam2.detach(), sigma, sigma2, grad, back, *whole))
        for a, b in zip(*out, strict=True):
            assert a.dtype == b.dtype and torch.equal(a, b)
        assert float((out[0][0][:, -1] == 0).float().mean()) > 0.2  # rays without density


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("skip_empty_rays", [True, False])
def test_invert_with_density_is_invert_then_with_density(dtype, skip_empty_rays):
    """invert_with_density reads Λ and σ at the inverse's result from the segments the search
    ended in (and takes Λ(near) when given): t, Λ, σ and Λ's gradient must equal invert then
    with_density to the bit, for levels on flat stretches, at the total (t on the next
    segment's start), beyond it (far), and on rays without density."""
    import nvsbench.methods.fields.grid_optical_depth as G

    rays, aabb, near, far = rays_some_missing(40, 16, (41, 42), dtype)
    base = zeroed_blocks(random_vertex_sigma((9, 9, 9), seed=12, floor=0.05)).to(dtype)
    base[2, 3, 2] = 0.0  # a zero vertex inside a live block: flat stretches between segments
    levels = torch.tensor([0.0, 0.05, 0.3, 0.5, 0.5, 0.9, 1.0, 1.0, 1.3], dtype=dtype)
    searched = []
    located = G._located

    def spy(start, end, t, j, a_j, e_j):
        out = located(start, end, t, j, a_j, e_j)
        searched.append(int((out[0] != j).sum()))
        return out

    for with_near in (True, False):
        out = []
        for shared in (True, False):
            v = base.clone().requires_grad_()
            od = G.GridOpticalDepth(v, aabb, rays, skip_empty_rays=skip_empty_rays)
            ends = od(torch.stack([near, far], dim=-1))
            tau = ((ends[:, 1] - ends[:, 0]).detach()[:, None] * levels).contiguous()
            if shared:
                G._located = spy
                try:
                    lam_near = ends[:, 0].detach() if with_near else None
                    t, lam, sigma = od.invert_with_density(tau, near, far, lam_near)
                finally:
                    G._located = located
            else:
                t = od.invert(tau, near, far)
                lam, sigma = od.with_density(t)
            (grad,) = torch.autograd.grad(lam.sum(), v)
            out.append((t, lam.detach(), sigma, grad))
        for a, b in zip(*out, strict=True):
            assert torch.equal(a, b)
    assert sum(searched) > 0  # some results left the segment their search ended in


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_with_density_is_lambda_and_density_from_one_lookup(dtype):
    """with_density(t) returns exactly what __call__ and density return, Λ's gradient
    included, at t before the origin, on segment ends, in empty stretches and past the box."""
    from nvsbench.methods.fields.grid_optical_depth import GridOpticalDepth

    r = random_rays(24, seed=29)
    inside = torch.tensor([[-0.375, 0.03, -0.544]], dtype=torch.float64).expand(3, 3)
    d = torch.tensor([[1.0, 0.0, 0.0], [0.0, -0.6, 0.8], [-0.48, 0.6, 0.64]], dtype=torch.float64)
    rays = Rays(torch.cat([r.origins, inside]).to(dtype), torch.cat([r.directions, d]).to(dtype))
    aabb = AABB.to(dtype)
    near, far, _ = ray_aabb(rays.origins, rays.directions, aabb)
    near = near.clamp_min(0.0)
    base = zeroed_blocks(random_vertex_sigma((9, 9, 9), seed=8, floor=0.05)).to(dtype)
    out = []
    for shared in (True, False):
        v = base.clone().requires_grad_()
        g = GridOpticalDepth(v, aabb, rays)
        frac = torch.linspace(-0.2, 1.2, 29, dtype=dtype)
        t = near[:, None] + (far - near)[:, None] * frac
        start, end, _, _ = whole_structure(g)
        t = torch.cat([t, -t[:, :2], start[:, 1:4], end[:, 1:4]], dim=1)
        lam, sigma = g.with_density(t) if shared else (g(t), g.density(t))
        (grad,) = torch.autograd.grad(lam.sum(), v)
        out.append((lam.detach(), sigma, grad))
    assert all(torch.equal(a, b) for a, b in zip(*out, strict=True))
    assert float((out[0][1] == 0).float().mean()) > 0.2 and float(out[0][1].max()) > 0
