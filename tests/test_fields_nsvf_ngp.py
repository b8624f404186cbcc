"""NSVF and Instant-NGP fields: interface, schedules (pruning, subdivision, occupancy), custom
gradients, and a short overfit on the lego_brick_32 scene."""

from __future__ import annotations

import pytest
import torch

from nvsbench.methods.encodings.sparse_voxels import ray_box_intervals_reference
from nvsbench.methods.fields.ngp import NGP
from nvsbench.methods.fields.nsvf import NSVF
from nvsbench.methods.integrators.quadrature import Quadrature
from nvsbench.methods.rays import Rays
from nvsbench.scenes.cameras import ray_aabb

AABB = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]


def _tiny_ngp(**kw) -> NGP:
    args = dict(
        n_levels=4,
        n_features=2,
        log2_table_size=12,
        base_resolution=4,
        max_resolution=32,
        hidden=32,
        occupancy_resolution=8,
        occupancy_every=1,
        occupancy_warmup=0.0,
    )
    args.update(kw)
    return NGP(AABB, **args)


def _tiny_nsvf(**kw) -> NSVF:
    args = dict(
        resolution=4,
        embed_dim=4,
        feature_frequencies=1,
        dir_frequencies=1,
        hidden=16,
        density_layers=1,
        color_layers=1,
    )
    args.update(kw)
    return NSVF(AABB, **args)


def _dirs(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)


@pytest.mark.parametrize("make", [_tiny_ngp, _tiny_nsvf])
def test_field_interface(make):
    f = make()
    x = torch.rand(2, 5, 3) * 2 - 1
    d = _dirs(10).reshape(2, 5, 3)
    sigma, rgb = f(x, d)
    assert sigma.shape == (2, 5) and rgb.shape == (2, 5, 3)
    assert bool((sigma >= 0).all()) and bool(((rgb >= 0) & (rgb <= 1)).all())
    assert torch.allclose(f.density(x), sigma)
    assert f.occupied(x).shape == (2, 5)
    with pytest.raises(ValueError, match="must match"):
        f(x, d[..., :2])


def test_occupancy_grid_ema_threshold_and_warmup():
    f = _tiny_ngp(occupancy_warmup=0.5, occupancy_every=2, occupancy_decay=0.5)
    grid = f.grid
    assert not grid.warm and bool(f.occupied(torch.zeros(3, 3)).all())
    sigma = torch.zeros(grid.ema.shape)
    sigma[10] = 100.0
    grid.update(sigma)
    grid.update(torch.zeros_like(sigma))
    assert float(grid.ema[10]) == 50.0 and float(grid.ema.sum()) == 50.0  # max(decay·ema, σ)
    assert int(grid.mask.sum()) == 1 and bool(grid.mask[10])
    # hooks: warm-up ends after 50 % of the steps; the grid is refreshed every 2 steps
    assert not f.on_step(0, 10) and not f.grid.warm
    f.on_step(2, 10)
    assert not f.grid.warm
    f.on_step(3, 10)  # not an update step
    assert not f.grid.warm
    f.on_step(4, 10)  # step + 1 = 5 = 0.5 · 10
    assert f.grid.warm


def test_occupancy_lookup_and_ray_bounds_match_brute_force():
    f = _tiny_ngp()
    f.grid.warm = True
    g = torch.Generator().manual_seed(0)
    f.grid.mask = torch.rand(f.grid.mask.shape, generator=g) < 0.05
    res = int(f.grid.resolution[0])
    ax = torch.arange(res)
    cells = torch.stack(torch.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
    size = 2.0 / res
    lo = -1.0 + cells[f.grid.mask].float() * size
    hi = lo + size
    x = torch.rand(2000, 3, generator=g) * 2.4 - 1.2
    inside_any = ((x[:, None] >= lo[None]) & (x[:, None] < hi[None])).all(-1).any(-1)
    assert torch.equal(f.occupied(x), inside_any)
    d = _dirs(300, seed=3)
    o = -3.0 * d + 0.5 * torch.randn(300, 3, generator=g)
    near, far, _ = ray_aabb(o, d, torch.tensor(AABB))
    rays = Rays(o, d)
    n_fast, f_fast = f.ray_bounds(rays, near, far)
    t_in, t_out, hit = ray_box_intervals_reference(rays, near, far, lo, hi)
    inf = torch.full_like(t_in, float("inf"))
    any_hit = hit.any(1)
    n_ref = torch.where(any_hit, torch.where(hit, t_in, inf).amin(1), far)
    f_ref = torch.where(any_hit, torch.where(hit, t_out, -inf).amax(1), far)
    assert torch.allclose(n_fast, n_ref, atol=1e-5) and torch.allclose(f_fast, f_ref, atol=1e-5)


def _bump_nsvf() -> NSVF:
    """σ = relu(10 · e_0) read straight from the interpolated embedding (no hidden layer, no
    frequencies), with e_0 = 1 at the 8 vertices of voxel (0, 0, 0) and 0 elsewhere."""
    f = _tiny_nsvf(feature_frequencies=0, density_layers=0, prune_gamma=0.5, prune_points=2)
    with torch.no_grad():
        lin = f.density_net[-1]
        lin.weight.zero_()
        lin.bias.zero_()
        lin.weight[0, 0] = 10.0
        f.voxels.embeddings.zero_()
        corner_rows = f.voxels.voxel_vertices[int(f.voxels.index_volume[0, 0, 0])]
        f.voxels.embeddings[corner_rows, 0] = 1.0
    return f


def test_pruning_removes_empty_voxels_and_keeps_occupied():
    f = _bump_nsvf()
    cells_before = f.voxels.cells.clone()
    # Brute force: a voxel stays iff some fixed point has exp(-σ) <= γ.
    pts = f.voxels.sample_points(2)
    expected = torch.exp(-f.density(pts)).amin(1) <= 0.5
    assert f.prune()
    kept = {tuple(c) for c in f.voxels.cells.tolist()}
    assert kept == {tuple(c) for c in cells_before[expected].tolist()}
    assert (0, 0, 0) in kept and (3, 3, 3) not in kept
    assert len(kept) < 64
    far_point = torch.tensor([[0.9, 0.9, 0.9]])
    assert not bool(f.occupied(far_point)) and float(f.density(far_point).detach()) == 0.0


def test_subdivision_in_on_step_keeps_the_field_and_reports_new_parameters():
    f = _tiny_nsvf(subdivide_at=[0.5], init_std=1.0).double()
    x = torch.rand(500, 3, dtype=torch.float64) * 2 - 1
    d = _dirs(500).double()
    before = f(x, d)
    old_param = f.voxels.embeddings
    assert not f.on_step(3, 10)
    assert f.on_step(4, 10)  # step + 1 = 5 = 0.5 · 10
    assert f.voxels.embeddings is not old_param and int(f.voxels.resolution[0]) == 8
    after = f(x, d)
    assert torch.allclose(after[0], before[0], atol=1e-10)
    assert torch.allclose(after[1], before[1], atol=1e-10)
    assert not f.on_step(5, 10)  # fires once


def test_periodic_pruning_fires_every_fraction():
    f = _bump_nsvf()
    f.prune_every = 0.25
    fired = [f.on_step(s, 20) for s in range(20)]
    # only the first periodic prune removes voxels; later ones find nothing to remove
    assert fired[4] and not any(fired[:4]) and not any(fired[5:])
    assert f.voxels.n_voxels < 64


def test_nsvf_ray_bounds_inside_box():
    f = _bump_nsvf()
    f.prune()
    d = _dirs(100, seed=4)
    o = -3.0 * d
    near, far, _ = ray_aabb(o, d, torch.tensor(AABB))
    n, fa = f.ray_bounds(Rays(o, d), near, far)
    assert bool((n >= near - 1e-6).all()) and bool((fa <= far + 1e-6).all())
    assert bool((fa >= n).all())


class _Clipped(Quadrature):
    """Quadrature on the interval the field's ``ray_bounds`` hook returns."""

    def render(self, field, rays, near, far, *, train, generator=None):
        with torch.no_grad():
            near, far = field.ray_bounds(rays, near, far)
        return super().render(field, rays, near, far, train=train, generator=generator)


# Loss reduction the overfit runs must reach in 50 steps (observed ≈ 6-10x).
OVERFIT_FACTOR = 4.0


def _overfit(field, ds, steps, lr, batch_rays=256, n_samples=16):
    from nvsbench.bench.cell.data import rays_from_images
    from nvsbench.bench.cell.train import train_field

    tr = ds.split("train")
    data = rays_from_images(tr.images, tr.poses, tr.focal, ds.aabb)
    torch.manual_seed(0)
    res = train_field(
        field, _Clipped(n_samples), data, steps=steps, batch_rays=batch_rays, lr=lr, seed=0
    )
    first = sum(res.losses[:5]) / 5
    last = sum(res.losses[-10:]) / 10
    return first, last


def test_ngp_overfits_lego_brick(lego_brick_32):
    f = NGP(
        lego_brick_32.aabb,
        n_levels=4,
        n_features=2,
        log2_table_size=13,
        base_resolution=4,
        max_resolution=48,
        hidden=32,
        occupancy_resolution=16,
        occupancy_every=4,
        occupancy_warmup=0.2,
    )
    first, last = _overfit(f, lego_brick_32, steps=50, lr=1e-2)
    assert last < first / OVERFIT_FACTOR, (first, last)


def test_nsvf_overfits_lego_brick(lego_brick_32):
    f = NSVF(
        lego_brick_32.aabb,
        resolution=8,
        embed_dim=8,
        feature_frequencies=2,
        dir_frequencies=2,
        hidden=32,
        density_layers=1,
        prune_at=[0.3, 0.6],
        subdivide_at=[0.3],
        embed_lr_scale=10.0,
    )
    first, last = _overfit(f, lego_brick_32, steps=50, lr=3e-3)
    assert last < first / OVERFIT_FACTOR, (first, last)
    assert int(f.voxels.resolution[0]) == 16
