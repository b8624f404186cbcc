"""Grid fields (ours_grid, Plenoxels, DVGO): exact optical depth of the fields themselves,
what upsampling / pruning / stage switches preserve, honest occupancy, short overfits."""

import math

import pytest
import torch
import torch.nn.functional as F
from grid_reference import DenseGridOpticalDepth, simpson_optical_depth

from nvsbench.methods.fields.dvgo import DVGO, DVGOVertexDensity, density_shift
from nvsbench.methods.fields.ours_grid import OursGrid
from nvsbench.methods.fields.plenoxels import Plenoxels
from nvsbench.methods.numerics.activations import inverse_softplus
from nvsbench.methods.rays import Rays
from nvsbench.scenes.cameras import ray_aabb

AABB = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]


def points(n, seed, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    x = (torch.rand(n, 3, generator=g, dtype=dtype) * 2 - 1) * 0.999
    d = F.normalize(torch.randn(n, 3, generator=g, dtype=dtype), dim=-1)
    return x, d


def rays_through_box(n, seed, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    o = torch.randn(n, 3, generator=g, dtype=dtype)
    o = 3.0 * o / o.norm(dim=-1, keepdim=True)
    d = 0.5 * (torch.rand(n, 3, generator=g, dtype=dtype) - 0.5) - o
    return Rays(o, d / d.norm(dim=-1, keepdim=True))


def randomize_(field, seed, scale=1.0):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in field.parameters():
            p.copy_(torch.randn(p.shape, generator=g, dtype=p.dtype) * scale)
    return field


# ---------------------------------------------------------------------------------- ours_grid
def test_ours_grid_upsample_leaves_field_unchanged():
    f = randomize_(OursGrid(AABB, resolution=8, upsample_to=[15], upsample_at=[0.5]), 0)
    x, d = points(2000, 1)
    sigma0, rgb0 = (t.detach() for t in f(x, d))
    assert f.on_step(50, 100) is True  # 0.5 * 100: the upsampling step
    assert f.resolution == (15, 15, 15)
    sigma1, rgb1 = f(x, d)
    assert torch.allclose(sigma1, sigma0, rtol=1e-5, atol=1e-6)
    assert torch.allclose(rgb1, rgb0, atol=1e-6)


def test_ours_grid_rejects_non_nested_upsampling():
    with pytest.raises(ValueError, match="not nested"):
        OursGrid(AABB, resolution=15, upsample_to=[31], upsample_at=[0.5])


def test_ours_grid_optical_depth_is_integral_of_its_density_and_inverts():
    f = randomize_(OursGrid(AABB, resolution=5, upsample_to=[], upsample_at=[]), 2).double()
    rays = rays_through_box(4, 3)
    near, far, hit = ray_aabb(rays.origins, rays.directions, f.aabb)
    assert hit.all()
    t = near[:, None] + (far - near)[:, None] * torch.tensor([0.1, 0.5, 0.9], dtype=torch.float64)
    lam = f.optical_depth(rays, t)
    ref = simpson_optical_depth(f.vertex_sigma(), f.aabb, rays, t)
    assert torch.allclose(lam, ref, rtol=1e-6)
    # the density the field evaluates is the one integrated: dΛ/dt = σ(t)
    tt = t.clone().requires_grad_(True)
    f.optical_depth(rays, tt).sum().backward()
    assert torch.allclose(tt.grad, f.density(rays.at(t)), rtol=1e-9)
    back = f.invert_optical_depth(rays, lam.detach(), near, far)
    assert torch.allclose(back, t, atol=1e-8)


def test_ours_grid_optical_depth_gradcheck_in_raw_weights():
    f = randomize_(OursGrid(AABB, resolution=3, upsample_to=[], upsample_at=[]), 4).double()
    rays = rays_through_box(2, 5)
    near, far, _ = ray_aabb(rays.origins, rays.directions, f.aabb)
    t = near[:, None] + (far - near)[:, None] * torch.tensor([0.3, 0.8], dtype=torch.float64)

    def lam(raw):
        return _with_raw(f, raw, rays, t)

    raw = f.raw.detach().clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lam, (raw,))


def _with_raw(field, raw, rays, t):
    """field.optical_depth with its raw weights replaced by ``raw`` (for gradcheck)."""
    saved = field.raw
    try:
        del field.raw
        field.raw = raw
        return field.optical_depth(rays, t)
    finally:
        del field.raw
        field.raw = saved


def test_ours_grid_prune_masks_empty_space_honestly():
    f = OursGrid(
        AABB,
        resolution=9,
        upsample_to=[],
        upsample_at=[],
        init_density=1e-3,
        prune_at=[0.5],
        prune_threshold=0.1,
    )
    with torch.no_grad():
        f.raw[0, 4, 4, 4] = 5.0  # one dense vertex at the centre
    f.on_step(50, 100)
    centre = torch.zeros(1, 3)
    corner = torch.tensor([[0.9, 0.9, 0.9]])
    assert f.occupied(centre).item() and not f.occupied(corner).item()
    x, d = points(5000, 6)
    off = ~f.occupied(x)
    assert off.any() and (f.density(x)[off] == 0).all()


# ---------------------------------------------------------------------------------- plenoxels
def test_plenoxels_prune_removes_empty_keeps_occupied():
    f = Plenoxels(AABB, resolution=9, init_density=0.0, prune_at=[0.2], prune_threshold=0.5)
    with torch.no_grad():
        f.density_raw[0, 2, 2, 2] = 3.0  # the only non-empty vertex, at world (-0.5, -0.5, -0.5)
    assert f.occupied(torch.tensor([[0.5, 0.5, 0.5]])).item()  # everything live before pruning
    f.on_step(20, 100)
    inside = torch.tensor([[-0.55, -0.45, -0.5]])
    far_away = torch.tensor([[0.5, 0.5, 0.5]])
    assert f.occupied(inside).item() and f.density(inside).item() > 0
    assert not f.occupied(far_away).item()
    assert 0 < f.mask.fraction_live() < 0.2
    x, d = points(5000, 7)
    off = ~f.occupied(x)
    assert (f.density(x)[off] == 0).all()
    # pruned voxels are never evaluated by query_field
    from nvsbench.methods.integrators.query import query_field

    rays = rays_through_box(64, 8, torch.float32)
    near, far, _ = ray_aabb(rays.origins, rays.directions, f.aabb)
    t = near[:, None] + (far - near)[:, None] * torch.linspace(0, 1, 32)
    s = query_field(f, rays, t)
    assert s.density_evals < 0.3 * t.numel()


def test_plenoxels_upsample_nested_preserves_sigma_and_rgb():
    f = randomize_(Plenoxels(AABB, resolution=5, upsample_to=[9], upsample_at=[0.5]), 9)
    x, d = points(2000, 10)
    sigma0, rgb0 = (t.detach() for t in f(x, d))
    assert f.on_step(50, 100) is True
    sigma1, rgb1 = f(x, d)
    assert torch.allclose(sigma1, sigma0, atol=1e-5) and torch.allclose(rgb1, rgb0, atol=1e-6)
    assert (f.density_raw >= 0).all()  # dead (negative) raw values come back as 0


def test_plenoxels_upsample_non_nested_preserves_vertex_values():
    f = randomize_(Plenoxels(AABB, resolution=5, upsample_to=[7], upsample_at=[0.5]), 11)
    axes = [torch.linspace(-1, 1, 7)] * 3
    verts = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    before = f.density(verts).detach()
    f.upsample(7)
    assert torch.allclose(f.vertex_sigma().reshape(-1), before, atol=1e-5)


def test_plenoxels_optical_depth_exact_and_tv():
    f = randomize_(Plenoxels(AABB, resolution=4, tv_density=1.0, tv_sh=1.0, tv_voxels=None), 12)
    f = f.double()
    rays = rays_through_box(3, 13)
    near, far, _ = ray_aabb(rays.origins, rays.directions, f.aabb)
    t = near[:, None] + (far - near)[:, None] * torch.tensor([0.4, 1.0], dtype=torch.float64)
    ref = simpson_optical_depth(f.vertex_sigma(), f.aabb, rays, t)
    assert torch.allclose(f.optical_depth(rays, t), ref, rtol=1e-6)
    reg = f.regularizer()
    assert reg.item() > 0
    reg.backward()
    assert f.density_raw.grad.abs().sum() > 0 and f.sh.grad.abs().sum() > 0


# ---------------------------------------------------------------------------------- dvgo
def test_dvgo_density_shift_starts_near_empty():
    voxel = 2.0 / 32
    shift = density_shift(1e-2, voxel)
    assert 1 - math.exp(-F.softplus(torch.tensor(shift)).item() * voxel) == pytest.approx(1e-2)
    f = DVGO(
        AABB, coarse_resolution=9, alpha_init_coarse=1e-3, fine_resolutions=[9], fine_upsample_at=[]
    )
    x, _ = points(100, 14)
    coarse_voxel = 2.0 / 8
    alpha = 1 - torch.exp(-f.density(x) * coarse_voxel)
    assert torch.allclose(alpha, torch.full_like(alpha, 1e-3), rtol=1e-4)


@pytest.mark.parametrize("cls", [DVGO, DVGOVertexDensity])
def test_dvgo_stage_switch_masks_by_coarse_occupancy(cls):
    f = cls(
        AABB,
        coarse_resolution=9,
        coarse_frac=0.3,
        fine_resolutions=[9, 17],
        fine_upsample_at=[0.6],
        alpha_init_coarse=1e-6,
        mask_alpha_threshold=1e-3,
    )
    names = [g["name"] for g in f.param_groups(0.1)]
    assert names == ["density", "color"]
    with torch.no_grad():
        f.coarse_density[0, 6, 6, 6] = 20.0  # dense coarse vertex at world (0.5, 0.5, 0.5)
    assert f.on_step(29, 100) is False
    assert f.on_step(30, 100) is True and f.fine
    assert [g["name"] for g in f.param_groups(0.1)] == ["density", "features", "mlp"]
    assert not f.coarse_density.requires_grad
    assert f.occupied(torch.tensor([[0.5, 0.5, 0.5]])).item()
    assert not f.occupied(torch.tensor([[-0.5, -0.5, -0.5]])).item()
    x, d = points(4000, 15)
    off = ~f.occupied(x)
    assert off.float().mean() > 0.6
    assert (f.density(x)[off] == 0).all() and (f.density(x)[~off] > 0).all()


@pytest.mark.parametrize("cls", [DVGO, DVGOVertexDensity])
def test_dvgo_progressive_scaling_preserves_fine_field(cls):
    f = cls(
        AABB,
        coarse_resolution=5,
        coarse_frac=0.1,
        fine_resolutions=[5, 9],
        fine_upsample_at=[0.5],
        mask_alpha_threshold=0.0,
    )
    f.on_step(10, 100)  # coarse -> fine (everything occupied with threshold 0)
    randomize_(f, 16, 0.5)
    x, d = points(2000, 17)
    s0, c0 = (t.detach() for t in f(x, d))
    assert f.on_step(50, 100) is True
    assert tuple(f.fine_density.shape[1:]) == (9, 9, 9)
    s1, c1 = f(x, d)
    assert torch.allclose(s1, s0, rtol=1e-5, atol=1e-6) and torch.allclose(c1, c0, atol=1e-6)


def test_dvgo_non_nested_scaling_preserves_raw_at_new_vertices():
    f = DVGO(
        AABB,
        coarse_resolution=5,
        coarse_frac=0.1,
        fine_resolutions=[5, 8],
        fine_upsample_at=[0.5],
        mask_alpha_threshold=0.0,
    )
    f.on_step(10, 100)
    randomize_(f, 18)
    axes = [torch.linspace(-1, 1, 8)] * 3
    verts = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    before = f.density(verts).detach()
    f.on_step(50, 100)
    raw = f.fine_density[0].reshape(-1)
    assert torch.allclose(F.softplus(raw + f.shift_fine), before, rtol=1e-5)


def test_dvgo_vertex_variant_optical_depth_exact():
    f = DVGOVertexDensity(AABB, coarse_resolution=4, fine_resolutions=[4], fine_upsample_at=[])
    f = randomize_(f, 19).double()
    rays = rays_through_box(3, 20)
    near, far, _ = ray_aabb(rays.origins, rays.directions, f.aabb)
    t = near[:, None] + (far - near)[:, None] * torch.tensor([0.5, 1.0], dtype=torch.float64)
    ref = simpson_optical_depth(f.vertex_sigma(), f.aabb, rays, t)
    assert torch.allclose(f.optical_depth(rays, t), ref, rtol=1e-6)
    assert not hasattr(DVGO, "optical_depth")  # the paper variant has no closed form


def test_inverse_softplus_used_by_upsampling_is_accurate():
    v = torch.tensor([1e-6, 0.1, 3.0, 80.0], dtype=torch.float64)
    assert torch.allclose(F.softplus(inverse_softplus(v)), v, rtol=1e-12)


# ---------------------------------------------------------------------------------- overfit
OVERFIT = {
    # field factory, steps, batch rays, lr, samples, required loss drop factor (measured:
    # ours_grid 36x, plenoxels 55x, dvgo 32x from the first 5 to the last 10 steps)
    "ours_grid": (
        lambda aabb: OursGrid(
            aabb,
            resolution=9,
            upsample_to=[17],
            upsample_at=[0.4],
            lr_density=0.3,
            lr_features=0.05,
            lr_mlp=0.01,
        ),
        80,
        512,
        0.05,
        32,
        10.0,
    ),
    "plenoxels": (
        lambda aabb: Plenoxels(
            aabb,
            resolution=9,
            upsample_to=[17],
            upsample_at=[0.4],
            prune_at=[0.6],
            prune_threshold=0.05,
            lr_density=1.0,
            lr_sh=0.1,
            tv_density=1e-5,
            tv_sh=1e-4,
        ),
        80,
        512,
        0.1,
        32,
        10.0,
    ),
    "dvgo": (
        lambda aabb: DVGO(
            aabb,
            coarse_resolution=9,
            coarse_frac=0.3,
            fine_resolutions=[9, 17],
            fine_upsample_at=[0.5],
            hidden=32,
            feature_dim=8,
            alpha_init_coarse=1e-2,
            fine_init_from_coarse=True,
            lr_density=0.3,
            lr_color=0.1,
            lr_features=0.1,
            lr_mlp=0.01,
        ),
        80,
        512,
        0.1,
        32,
        10.0,
    ),
}


@pytest.fixture
def one_thread():
    """Short training runs are several times faster on one thread when the CPU is shared."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("name", list(OVERFIT))
def test_overfit_lego_brick(name, lego_brick_32, one_thread):
    from nvsbench.bench.cell.data import rays_from_images
    from nvsbench.bench.cell.train import train_field
    from nvsbench.methods.integrators.quadrature import Quadrature

    make, steps, batch, lr, samples, factor = OVERFIT[name]
    split = lego_brick_32.split("train")
    data = rays_from_images(split.images, split.poses, split.focal, lego_brick_32.aabb)
    torch.manual_seed(0)
    field = make(torch.as_tensor(lego_brick_32.aabb).tolist())
    res = train_field(
        field, Quadrature(samples), data, steps=steps, batch_rays=batch, lr=lr, seed=0
    )
    first = sum(res.losses[:5]) / 5
    last = sum(res.losses[-10:]) / 10
    assert res.steps_done == steps
    assert last < first / factor, (name, first, last)


def test_sampled_tv_equals_full_tv_when_every_voxel_is_alike():
    from nvsbench.methods.encodings.total_variation import total_variation
    from nvsbench.methods.fields.plenoxels import sampled_total_variation
    from nvsbench.methods.numerics.interpolation import channels_first

    res = (5, 6, 7)
    axes = [torch.linspace(0, 1, r, dtype=torch.float64) for r in res]
    gx, gy, gz = torch.meshgrid(*axes, indexing="ij")
    grid_cl = torch.stack([2 * gx + gy, gz - 3 * gy], dim=-1)  # affine: same TV in each voxel
    full = total_variation(channels_first(grid_cl))
    mask = torch.ones(4, 5, 6, dtype=torch.bool)
    sampled = sampled_total_variation(
        grid_cl.reshape(-1, 2), res, mask, 50, torch.Generator().manual_seed(0)
    )
    assert sampled.item() == pytest.approx(full.item(), rel=1e-12)


@pytest.mark.parametrize(
    "name",
    [
        "dvgo",
        "dvgo_paper",
        "plenoxels",
        "plenoxels_paper",
        "ours_grid",
        "ours_grid_paper",
        "ours_grid15",
        "ours_grid31",
    ],
)
def test_configs_instantiate_and_schedules_are_valid(name):
    from pathlib import Path

    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    path = Path(__file__).resolve().parent.parent / "configs" / "field" / f"{name}.yaml"
    cfg = OmegaConf.load(path)
    assert cfg.name == name and {"lr", "batch_rays"} <= set(cfg.optim)
    assert {"smoke", "quick", "standard", "paper"} <= set(cfg.steps)
    impl = cfg.impl
    if name.endswith("_paper"):  # paper-scale grids are large: check the kwargs on a tiny copy
        small = OmegaConf.to_container(impl)
        for key in ("resolution", "coarse_resolution"):
            if key in small:
                small[key] = 5
        if "upsample_to" in small:
            small["upsample_to"] = [9, 17, 33][: len(small["upsample_to"])]
        if "fine_resolutions" in small:
            small["fine_resolutions"] = [5 + 4 * i for i in range(len(small["fine_resolutions"]))]
        impl = OmegaConf.create(small)
    field = instantiate(impl, aabb=AABB)
    x, d = points(64, 21)
    sigma, rgb = field(x, d)
    assert sigma.shape == (64,) and rgb.shape == (64, 3) and (sigma >= 0).all()
    steps = int(cfg.steps.smoke)
    for step in range(steps):  # every scheduled event runs at a tiny budget
        field.on_step(step, steps)
    assert torch.isfinite(field(x, d)[1]).all()


@pytest.mark.parametrize("cls", [OursGrid, Plenoxels])
def test_pruned_grid_skips_empty_voxels_without_changing_optical_depth(cls):
    """optical_depth_along skips voxels the mask declares empty; Λ and its inverse must equal
    the unskipped integral (and Simpson), and one structure must serve many queries."""
    kwargs = dict(upsample_to=[], upsample_at=[])
    f = randomize_(cls(AABB, resolution=9, **kwargs), 6).double()
    live = torch.zeros(9, 9, 9, dtype=torch.bool)
    live[2:6, 3:8, 1:5] = True  # a live block: most voxels have no live corner
    f.mask.set(live)
    assert 0.05 < f.mask.voxel.float().mean() < 0.5
    rays = rays_through_box(6, 8)
    near, far, hit = ray_aabb(rays.origins, rays.directions, f.aabb)
    assert hit.all()
    t = near[:, None] + (far - near)[:, None] * torch.linspace(0, 1, 7, dtype=torch.float64)
    along = f.optical_depth_along(rays)
    full = DenseGridOpticalDepth(f.vertex_sigma(), f.aabb, rays)  # no skipping
    lam = along(t)
    torch.testing.assert_close(lam, full(t), rtol=1e-12, atol=1e-12)
    ref = simpson_optical_depth(f.vertex_sigma().detach(), f.aabb, rays, t)
    assert torch.allclose(lam.detach(), ref, rtol=1e-6, atol=1e-9)
    assert float(lam.detach()[:, -1].min()) > 0  # every ray crosses live density
    tau = lam.detach() - along(near[:, None]).detach()
    back = along.invert(tau, near, far)
    lam_near = along(near[:, None]).detach()
    torch.testing.assert_close(along(back).detach() - lam_near, tau, atol=1e-9, rtol=0)
    assert bool((back <= t + 1e-9).all())  # the smallest t on flat (empty) stretches
    torch.testing.assert_close(f.optical_depth(rays, t), lam)
