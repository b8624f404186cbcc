"""3D Gaussian splatting: the ``gaussians`` field and the ``splat`` rasteriser.

The tiled, vectorised rasteriser against a per-pixel loop over every Gaussian (no tiles),
renders and gradients; gradcheck in float64; the clamps (α ≤ 0.99, α < 1/255 skipped, stop at
T < 1e-4); the white background; tile binning at tile and image borders; the projection
against the cameras' convention; adaptive density control (clone / split / prune / opacity
reset) and the optimiser state it carries; SSIM against the evaluation's reference; the
capability rules (splat only with Gaussians, Gaussians not yet with ray integrators).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from nvsbench.bench.cell.data import composite_render, rays_from_images
from nvsbench.bench.cell.evaluate import pixel_psnr, render_batch, render_view
from nvsbench.bench.cell.train import carry_optimizer_state, make_optimizer, train_field
from nvsbench.bench.config import catalog
from nvsbench.bench.stats.metrics import ssim_reference
from nvsbench.configs import CONFIG_DIR
from nvsbench.methods.camera import Camera
from nvsbench.methods.fields.base import CapabilityError, SplatGaussians, Splats
from nvsbench.methods.fields.gaussians import GaussianField, _knn_brute, covariance, knn_scale
from nvsbench.methods.fields.plenoxels import Plenoxels
from nvsbench.methods.integrators import splat as S
from nvsbench.methods.integrators.quadrature import Quadrature
from nvsbench.methods.numerics.ssim import ssim_map
from nvsbench.scenes.cameras import look_at, project_points

FOCAL = 20.0


def camera(w: int = 16, h: int = 16, eye=(0.0, -3.0, 0.0), dtype=torch.float64) -> Camera:
    return Camera(torch.tensor(look_at(np.array(eye)), dtype=dtype), FOCAL, w, h)


def make_field(means, log_scales, quats=None, opacity=None, rgb=None, dtype=torch.float64):
    """A GaussianField holding exactly these Gaussians (SH degree 0: colour = rgb)."""
    means = torch.as_tensor(means, dtype=dtype)
    n = means.shape[0]
    torch.manual_seed(0)
    f = GaussianField(n_init=max(n, 4), sh_degree=0).to(dtype)
    with torch.no_grad():
        g = torch.Generator().manual_seed(1)
        quats = torch.randn(n, 4, generator=g, dtype=dtype) if quats is None else quats
        opacity = torch.full((n,), 0.6, dtype=dtype) if opacity is None else opacity
        rgb = torch.rand(n, 3, generator=g, dtype=dtype) if rgb is None else rgb
        opacity = torch.as_tensor(opacity, dtype=dtype)
        f.means = torch.nn.Parameter(means.clone())
        f.log_scales = torch.nn.Parameter(torch.as_tensor(log_scales, dtype=dtype).clone())
        f.quats = torch.nn.Parameter(torch.as_tensor(quats, dtype=dtype).clone())
        f.opacity_logits = torch.nn.Parameter(torch.log(opacity / (1 - opacity)))
        dc = (torch.as_tensor(rgb, dtype=dtype) - 0.5) / 0.28209479177387814
        f.sh_dc = torch.nn.Parameter(dc[:, :, None].clone())
        f.sh_rest = torch.nn.Parameter(torch.zeros(n, 3, 0, dtype=dtype))
    f._reset_stats()
    return f


def random_field(n: int = 12, seed: int = 0, dtype=torch.float64) -> GaussianField:
    g = torch.Generator().manual_seed(seed)
    means = 0.6 * (torch.rand(n, 3, generator=g, dtype=dtype) - 0.5)
    log_scales = torch.log(0.05 + 0.15 * torch.rand(n, 3, generator=g, dtype=dtype))
    opacity = 0.2 + 0.75 * torch.rand(n, generator=g, dtype=dtype)
    return make_field(means, log_scales, opacity=opacity, dtype=dtype)


def reference_render(field, cam: Camera, dilation: float = S.DILATION):
    """Per pixel, every Gaussian in depth order (no tiles), the rules as a loop: skip outside
    the 3σ ellipse or α < 1/255, α ≤ 0.99, stop before T would fall below 1e-4."""
    g = field.splats(cam.center)
    proj = S.project_gaussians(g.means, g.covariances, cam, dilation=dilation)
    order = torch.sort(proj.depths.detach(), stable=True).indices.tolist()
    rgb, opacity, depth, pairs = [], [], [], 0
    for j in range(cam.height):
        for i in range(cam.width):
            px, py = i + 0.5, j + 0.5
            t = torch.ones((), dtype=g.means.dtype)
            c = torch.zeros(3, dtype=g.means.dtype)
            z = torch.zeros((), dtype=g.means.dtype)
            for k in order:
                if proj.radii[k] <= 0:
                    continue
                dx, dy = px - proj.means2d[k, 0], py - proj.means2d[k, 1]
                a, b, cc = proj.conics[k]
                q = 0.5 * (a * dx * dx + cc * dy * dy) + b * dx * dy
                if q > 4.5:
                    continue
                alpha = torch.clamp(g.opacities[k] * torch.exp(-q), max=S.ALPHA_MAX)
                if alpha < S.ALPHA_MIN:
                    continue
                test_t = t * (1 - alpha)
                if test_t < S.T_MIN:
                    break
                c = c + alpha * t * g.colors[k]
                z = z + alpha * t * proj.depths[k]
                t = test_t
                pairs += 1
            rgb.append(c)
            opacity.append(1 - t)
            depth.append(z)
    scale = S.ray_distance_scale(cam, g.means.dtype)
    return torch.stack(rgb), torch.stack(opacity), torch.stack(depth) * scale, pairs


def grads(field, loss) -> list[torch.Tensor]:
    params = [field.means, field.log_scales, field.quats, field.opacity_logits, field.sh_dc]
    return torch.autograd.grad(loss, params)


# --- the rasteriser against the per-pixel reference ---


@pytest.mark.parametrize("backend", ["torch", "numba"])
@pytest.mark.parametrize("tile", [16, 4, 5])
def test_tiled_render_and_gradients_equal_per_pixel_reference(tile, backend):
    field = random_field(12)
    cam = camera(16, 12)  # not square, 5 does not divide it: partial tiles
    out = S.Splat(tile=tile, backend=backend).render_image(field, cam, train=False)
    rgb, opacity, depth, pairs = reference_render(field, cam)
    assert pairs > 100  # the Gaussians overlap: compositing order matters
    torch.testing.assert_close(out.rgb, rgb, rtol=0, atol=1e-5)
    torch.testing.assert_close(out.opacity, opacity, rtol=0, atol=1e-5)
    torch.testing.assert_close(out.depth, depth, rtol=0, atol=1e-5)
    assert out.density_evals == out.color_evals == pairs and out.n_rays == 16 * 12
    w = torch.linspace(0.1, 1.0, 3 * 16 * 12, dtype=torch.float64).reshape(-1, 3)
    fast = grads(field, (out.rgb * w).sum() + out.opacity.sum() + 0.1 * out.depth.sum())
    ref = grads(field, (rgb * w).sum() + opacity.sum() + 0.1 * depth.sum())
    for a, b in zip(fast, ref, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_render_in_float32_matches_reference_to_1e5(backend):
    field = random_field(12, seed=3, dtype=torch.float32)
    cam = camera(12, 12, dtype=torch.float32)
    out = S.Splat(tile=16, backend=backend).render_image(field, cam, train=False)
    rgb, opacity, _, _ = reference_render(field, cam)
    torch.testing.assert_close(out.rgb, rgb, rtol=0, atol=1e-5)
    torch.testing.assert_close(out.opacity, opacity, rtol=0, atol=1e-5)


class FixedGaussians:
    """The field's maths on given tensors (SplatGaussians), for gradcheck's inputs."""

    def __init__(self, means, log_scales, quats, logits, dc):
        self.means, self.log_scales, self.quats, self.logits, self.dc = (
            means,
            log_scales,
            quats,
            logits,
            dc,
        )

    def splats(self, camera_center):
        rgb = (0.28209479177387814 * self.dc[..., 0] + 0.5).clamp(0, 1)
        return Splats(
            self.means, covariance(self.log_scales, self.quats), torch.sigmoid(self.logits), rgb
        )

    def observe_projection(self, means2d, radii, image_size):
        pass


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_gradcheck_float64_few_gaussians(backend):
    base = random_field(3, seed=5)
    cam = camera(8, 8, eye=(0.0, -2.0, 0.3))
    splat = S.Splat(tile=4, backend=backend)

    def render(*params):
        out = splat.render_image(FixedGaussians(*params), cam, train=False)
        return out.rgb, out.opacity, out.depth

    inputs = tuple(
        p.detach().clone().requires_grad_(True)
        for p in (base.means, base.log_scales, base.quats, base.opacity_logits, base.sh_dc)
    )
    assert torch.autograd.gradcheck(render, inputs, eps=1e-6, atol=1e-5, rtol=1e-4)


# --- clamps, background, projection ---


def stacked_field(opacities, colors):
    """Gaussians on the camera axis one behind the other (nearest first), wide and round."""
    n = len(opacities)
    means = torch.tensor([[0.0, 0.3 * k, 0.0] for k in range(n)], dtype=torch.float64)
    return make_field(
        means,
        torch.full((n, 3), math.log(0.5), dtype=torch.float64),
        quats=torch.tensor([[1.0, 0, 0, 0]] * n, dtype=torch.float64),
        opacity=torch.tensor(opacities, dtype=torch.float64),
        rgb=torch.tensor(colors, dtype=torch.float64),
    )


def centre_pixel(out, cam):
    k = (cam.height // 2) * cam.width + cam.width // 2
    return out.rgb[k], out.opacity[k]


def test_alpha_clamped_at_099():
    cam = camera(15, 15)  # odd: the centre pixel's centre is on the optical axis
    out = S.Splat().render_image(stacked_field([0.99999], [[1.0, 0, 0]]), cam, train=False)
    rgb, op = centre_pixel(out, cam)
    assert float(out.opacity.max()) == pytest.approx(S.ALPHA_MAX, abs=1e-12)
    torch.testing.assert_close(rgb, torch.tensor([0.99, 0, 0], dtype=torch.float64))


def test_alpha_below_1_over_255_is_skipped():
    cam = camera(16, 16)
    out = S.Splat().render_image(stacked_field([0.003], [[1.0, 1, 1]]), cam, train=False)
    assert float(out.opacity.abs().max()) == 0.0 and out.density_evals == 0


def test_stops_before_transmittance_below_1e4():
    # α = 0.98 each at the centre: T = 0.02, 4e-4, then 8e-6 < 1e-4, so the third is left out
    cam = camera(15, 15)
    field = stacked_field([0.98, 0.98, 0.98], [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    out = S.Splat().render_image(field, cam, train=False)
    rgb, op = centre_pixel(out, cam)
    assert float(op) == pytest.approx(1 - 0.02**2, abs=1e-12)
    torch.testing.assert_close(rgb, torch.tensor([0.98, 0.02 * 0.98, 0.0]).double())
    assert float(out.opacity.min()) > 0  # off the centre α is smaller and the third shows


@pytest.mark.parametrize("segment", [1, 2, 64])
def test_segments_stop_like_one_pass(segment):
    # opaque Gaussians in front: most pixels stop early, the lists go on behind them
    field = random_field(30, seed=7)
    with torch.no_grad():
        field.opacity_logits[:] = 4.0
    cam = camera(12, 12)
    g = field.splats(cam.center)
    proj = S.project_gaussians(g.means, g.covariances, cam, opacities=g.opacities)
    bins = S.bin_tiles(proj.means2d, proj.reach, proj.depths, 12, 12, 4)
    rgb, op, _, pairs = S.composite_tiles(
        proj, g.opacities, g.colors, bins, 12, 12, segment=segment
    )
    ref_rgb, ref_op, _, ref_pairs = reference_render(field, cam)
    torch.testing.assert_close(rgb, ref_rgb, rtol=0, atol=1e-10)
    torch.testing.assert_close(op, ref_op, rtol=0, atol=1e-10)
    assert pairs == ref_pairs and float(ref_op.max()) > 1 - 1e-3


def test_white_background_where_nothing_is_drawn():
    cam = camera(16, 16)
    behind = stacked_field([0.9], [[0.0, 0, 0]])
    with torch.no_grad():
        behind.means[:] = torch.tensor([[0.0, -4.0, 0.0]], dtype=torch.float64)  # behind
    out = S.Splat().render_image(behind, cam, train=False)
    assert float(out.opacity.abs().max()) == 0.0 and float(out.rgb.abs().max()) == 0.0
    assert torch.equal(composite_render(out.rgb, out.opacity), torch.ones(256, 3).double())


def test_projection_matches_camera_convention_and_ewa_of_isotropic_gaussian():
    cam = camera(20, 16, eye=(0.5, -3.0, 0.8))
    pts = torch.tensor([[0.1, 0.2, -0.3], [0.0, 0.0, 0.0], [-0.4, 0.3, 0.2]], dtype=torch.float64)
    sigma = 0.05
    cov = torch.eye(3, dtype=torch.float64).expand(3, 3, 3) * sigma**2
    proj = S.project_gaussians(pts, cov, cam, dilation=0.0)
    px, depth = project_points(pts.numpy(), cam.c2w.numpy(), 16, 20, FOCAL)
    np.testing.assert_allclose(proj.means2d.numpy(), px, atol=1e-12)
    np.testing.assert_allclose(proj.depths.numpy(), depth, atol=1e-12)
    # the world origin is on the optical axis? no: check the axis point directly
    axis = cam.center - 3.0 * cam.c2w[:3, 2]  # 3 units along the viewing direction
    p = S.project_gaussians(axis[None], cov[:1], cam, dilation=S.DILATION)
    var = (FOCAL * sigma / 3.0) ** 2 + S.DILATION
    torch.testing.assert_close(p.conics[0], torch.tensor([1 / var, 0.0, 1 / var]).double())
    torch.testing.assert_close(p.means2d[0], torch.tensor([10.0, 8.0]).double())
    assert float(p.radii[0]) == pytest.approx(3 * math.sqrt(var))


def test_camera_rays_are_the_datasets_rays():
    poses = np.stack([look_at(np.array([0.3, -3.0, 1.0]))])
    images = np.zeros((1, 6, 5, 4), dtype=np.float32)
    data = rays_from_images(images, poses, 7.0, np.array([[-1.0] * 3, [1.0] * 3]))
    rays = data.camera(0).rays()
    torch.testing.assert_close(rays.origins, data.rays.origins)
    torch.testing.assert_close(rays.directions, data.rays.directions)


def test_near_plane_and_off_screen_gaussians_are_culled():
    cam = camera(16, 16)
    pts = torch.tensor([[0.0, -2.9, 0.0], [50.0, 0.0, 0.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    cov = torch.eye(3, dtype=torch.float64).expand(3, 3, 3) * 0.01
    proj = S.project_gaussians(pts, cov, cam)
    assert proj.radii.tolist()[:2] == [0.0, 0.0] and float(proj.radii[2]) > 0


# --- tile binning ---


def test_gaussian_straddling_tile_corner_is_listed_in_every_touched_tile():
    means2d = torch.tensor([[8.0, 8.0], [3.0, 3.0], [30.0, 2.0]], dtype=torch.float64)
    radii = torch.tensor([2.0, 1.0, 3.0], dtype=torch.float64)  # the last is off screen
    depths = torch.tensor([2.0, 1.0, 1.5], dtype=torch.float64)
    bins = S.bin_tiles(means2d, radii, depths, 16, 16, 8)
    assert (bins.tiles_x, bins.tiles_y) == (2, 2)
    assert bins.counts.tolist() == [2, 1, 1, 1]
    assert bins.ids[0, :2].tolist() == [1, 0]  # depth order: Gaussian 1 (depth 1) first
    assert bins.ids[1:, 0].tolist() == [0, 0, 0]
    assert bins.pad == 3 and bins.ids[1:, 1:].eq(3).all()


def test_gaussian_partly_off_screen_is_clipped_to_the_image():
    cam = camera(12, 12)
    field = random_field(6, seed=2)
    with torch.no_grad():
        field.means[:, 0] += 0.6  # several hang over the right border
    outs = [S.Splat(tile=t).render_image(field, cam, train=False) for t in (1, 3, 8, 64)]
    for o in outs[1:]:
        torch.testing.assert_close(o.rgb, outs[0].rgb, rtol=0, atol=1e-12)
        assert o.density_evals == outs[0].density_evals


def test_empty_field_renders_background():
    f = random_field(4)
    with torch.no_grad():
        f.opacity_logits[:] = -20.0
    out = S.Splat().render_image(f, camera(), train=False)
    assert float(out.opacity.max()) == 0.0


# --- the field: covariance, density control, optimiser state ---


def test_covariance_from_scale_and_rotation():
    q = torch.tensor([[math.cos(math.pi / 8), 0.0, 0.0, math.sin(math.pi / 8)]]).double()
    cov = covariance(torch.log(torch.tensor([[2.0, 1.0, 0.5]])).double(), q)[0]
    r = torch.tensor([[1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, math.sqrt(2)]]).double()
    r = r / math.sqrt(2)  # 45° about z
    expected = r @ torch.diag(torch.tensor([4.0, 1.0, 0.25]).double()) @ r.T
    torch.testing.assert_close(cov, expected)


def test_grid_knn_scale_equals_brute_force():
    torch.manual_seed(0)
    x = torch.rand(6000, 3, dtype=torch.float64) * torch.tensor([2.0, 1.0, 0.5]).double()
    torch.testing.assert_close(knn_scale(x), _knn_brute(x, x, 3).sqrt())  # grid path: n > 4096


def hand_made_field():
    # 0: small, hot -> cloned; 1: large, hot -> split; 2: transparent -> pruned; 3: cold, kept
    f = make_field(
        torch.tensor([[0.0, 0, 0], [0.5, 0, 0], [0, 0.5, 0], [0, 0, 0.5]]),
        torch.log(torch.tensor([[0.01] * 3, [0.2, 0.1, 0.1], [0.01] * 3, [0.01] * 3])),
        quats=torch.tensor([[1.0, 0, 0, 0]] * 4),
        opacity=torch.tensor([0.5, 0.5, 0.001, 0.5]),
        dtype=torch.float32,
    )
    f.grad_accum = torch.tensor([3e-3, 3e-3, 0.0, 1e-5])
    f.grad_count = torch.tensor([3.0, 3.0, 1.0, 1.0])
    return f


def test_density_control_clones_splits_and_prunes():
    f = hand_made_field()
    old = {k: v.detach().clone() for k, v in f._params().items()}
    torch.manual_seed(0)
    f.densify_and_prune(prune_large=False)
    assert f.n_gaussians == 5  # 4 + 1 clone + 2 children - 1 split original - 1 pruned
    m = f.means.detach()
    # kept in order: 0, 3, the clone of 0, then the two children of 1
    torch.testing.assert_close(m[0], old["means"][0])
    torch.testing.assert_close(m[1], old["means"][3])
    torch.testing.assert_close(m[2], old["means"][0])
    torch.testing.assert_close(
        f.log_scales[3:].detach(), (old["log_scales"][1] - math.log(1.6)).expand(2, 3)
    )
    assert torch.all((m[3:] - old["means"][1]).abs() < 1.0)
    assert not torch.equal(m[3], m[4])  # sampled apart
    src = f.optimizer_carry()[0][2]
    assert src.tolist() == [0, 3, -1, -1, -1]
    assert f.grad_accum.shape == (5,) and float(f.grad_accum.sum()) == 0.0


def test_density_control_prunes_large_after_opacity_reset():
    f = hand_made_field()
    f.grad_accum.zero_()
    f.max_radii = torch.tensor([1.0, 1.0, 1.0, 25.0])  # 3 is too wide on screen
    f.densify_and_prune(prune_large=True)
    # 1 is wider than 0.1 x spatial_lr_scale? 0.2 < 0.35: kept; 2 transparent; 3 wide
    assert f.n_gaussians == 2


def test_opacity_reset_and_adam_state_carried_over():
    f = hand_made_field()
    opt = make_optimizer(f, 1e-3)
    f.means.grad = torch.ones_like(f.means)
    for p in f.parameters():
        if p.grad is None:
            p.grad = torch.ones_like(p)
    opt.step()
    means_state = opt.state[f.means]["exp_avg"].clone()
    torch.manual_seed(0)
    f.densify_and_prune(prune_large=False)
    f.reset_opacity()
    assert float(f.opacities.max()) <= 0.01 + 1e-7
    new = make_optimizer(f, 1e-3)
    carry_optimizer_state(opt, new, f.optimizer_carry())
    st = new.state[f.means]
    torch.testing.assert_close(st["exp_avg"][:2], means_state[[0, 3]])
    assert float(st["exp_avg"][2:].abs().sum()) == 0.0
    assert float(new.state[f.opacity_logits]["exp_avg"].abs().sum()) == 0.0


def test_training_render_feeds_gradient_statistics():
    f = random_field(8, dtype=torch.float32)
    out = S.Splat().render_image(f, camera(dtype=torch.float32), train=True)
    out.rgb.sum().backward()
    f.on_step(0, 1000)
    assert f.grad_count.sum() > 0 and f.grad_accum.sum() > 0
    assert f._observed is None  # consumed: the field deep-copies for checkpoints


def test_sh_degree_schedule():
    torch.manual_seed(0)
    f = GaussianField(n_init=8, sh_degree=2, sh_every=0.1, densify_until=0.0)
    seen = []
    for step in range(100):
        f.on_step(step, 100)
        seen.append(f.active_sh_degree)
    assert seen[8] == 0 and seen[9] == 1 and seen[19] == 2 and seen[-1] == 2


def test_ssim_interior_equals_the_evaluation_reference():
    g = torch.Generator().manual_seed(0)
    a = torch.rand(20, 18, 3, generator=g, dtype=torch.float64)
    b = (a + 0.2 * torch.rand(20, 18, 3, generator=g, dtype=torch.float64)).clamp(0, 1)
    inner = ssim_map(a, b)[5:-5, 5:-5].mean()
    assert float(inner) == pytest.approx(ssim_reference(a.numpy(), b.numpy()), abs=1e-10)


# --- capabilities, harness paths ---


def test_splat_pairs_only_with_gaussians_and_gaussians_with_ray_integrators_too():
    splat, quad = S.Splat(), Quadrature(n_samples=4)
    assert splat.missing_capabilities(GaussianField) == []
    assert splat.missing_capabilities(Plenoxels) == [SplatGaussians.__name__]
    assert quad.missing_capabilities(GaussianField) == []  # a density field as well
    with pytest.raises(CapabilityError, match="Plenoxels"):
        splat.render_image(Plenoxels(resolution=5), camera(dtype=torch.float32), train=False)
    rays = camera(dtype=torch.float32).rays()
    n = len(rays)
    with pytest.raises(TypeError, match="whole images"):
        splat.render(random_field(4), rays, torch.ones(n), torch.ones(n), train=False)


def test_catalog_skips_incompatible_pairs_with_the_reason():
    load = lambda g, n: OmegaConf.load(CONFIG_DIR / g / f"{n}.yaml")  # noqa: E731
    why = catalog.pair_mismatch(load("field", "plenoxels"), load("integrator", "splat"))
    assert "splat" in why and "SplatGaussians" in why and "plenoxels" in why
    gaussians, quadrature = load("field", "gaussians"), load("integrator", "quadrature")
    assert catalog.pair_mismatch(gaussians, quadrature) is None  # a density field too
    assert catalog.pair_mismatch(gaussians, load("integrator", "splat")) is None
    # ... but sweeps of every method pair it with splat alone (its config's sweep_with)
    why = catalog.sweep_exclusion(gaussians, quadrature)
    assert "gaussians" in why and "splat" in why and "experiment=gaussians" in why
    assert catalog.sweep_exclusion(gaussians, load("integrator", "splat")) is None
    assert catalog.sweep_exclusion(load("field", "plenoxels"), quadrature) is None
    pairs = catalog.compatible_pairs()
    assert ("gaussians", "splat") in pairs and ("plenoxels", "quadrature") in pairs
    assert ("gaussians", "quadrature") not in pairs and ("plenoxels", "splat") not in pairs
    assert ("gaussians", "quadrature") in catalog.compatible_pairs(restricted=False)


def test_training_on_images_and_pixel_evaluation(lego_brick_32):
    split = lego_brick_32.split("train")
    data = rays_from_images(split.images, split.poses, split.focal, lego_brick_32.aabb)
    torch.manual_seed(0)
    field = GaussianField(aabb=lego_brick_32.aabb.tolist(), n_init=300, sh_degree=1)
    splat = S.Splat()
    before = pixel_psnr(field, splat, data)
    res = train_field(field, splat, data, steps=40, batch_rays=1, lr=1.6e-4, lr_final=1.6e-6)
    after = pixel_psnr(field, splat, data)
    assert res.rays_per_step == 32 * 32 and res.steps_done == 40
    assert after > before + 1.0, (before, after)
    # a subset of pixels is drawn from the views it comes from
    sub = data.index(torch.tensor([5, 1500, 4000, 7000]))
    rgb = render_batch(field, splat, sub)[0]
    full = torch.cat([render_view(field, splat, data, k)[0] for k in range(8)])
    torch.testing.assert_close(rgb, full[sub.pixels])
