"""The gaussians field as a density field: its σ, colour and optical depth are the density
maths' (methods/fields/gaussian_density.py) on the peak densities the field derives from its
opacities, a centre ray's opacity is the splat's, and ray training drives density control."""

from __future__ import annotations

import math

import pytest
import torch

from nvsbench.bench.cell.train import make_optimizer
from nvsbench.methods.fields.base import ExactOpticalDepth
from nvsbench.methods.fields.gaussian_density import (
    GaussianParams,
    optical_depth,
    point_density,
    point_radiance,
)
from nvsbench.methods.fields.gaussians import GaussianField
from nvsbench.methods.integrators.opacity_inversion import OursUnbiased
from nvsbench.methods.integrators.quadrature import Quadrature
from nvsbench.methods.rays import Rays


def one_gaussian(scale: float, alpha: float, dtype=torch.float64) -> GaussianField:
    torch.manual_seed(0)
    f = GaussianField([[-1.0] * 3, [1.0] * 3], n_init=4, sh_degree=0).to(dtype)
    with torch.no_grad():
        keep = slice(0, 1)
        f.means = torch.nn.Parameter(torch.zeros(1, 3, dtype=dtype))
        f.log_scales = torch.nn.Parameter(torch.full((1, 3), math.log(scale), dtype=dtype))
        f.quats = torch.nn.Parameter(f.quats.data[keep].clone())
        f.opacity_logits = torch.nn.Parameter(
            torch.tensor([math.log(alpha / (1 - alpha))], dtype=dtype)
        )
        f.sh_dc = torch.nn.Parameter(torch.full((1, 3, 1), 0.3, dtype=dtype))
        f.sh_rest = torch.nn.Parameter(f.sh_rest.data[keep].clone())
    f._reset_stats()
    return f


def centre_ray_opacity(alpha: float, k: float = 3.0) -> float:
    """1 − exp(−Λ) through the centre of an isotropic Gaussian of peak −log(1 − α)/(√(2π) s),
    truncated at k σ (lowered by ε = exp(−k²/2)): Λ = −log(1 − α)(erf(k/√2) − ε 2k/√(2π))."""
    eps = math.exp(-0.5 * k * k)
    lam = -math.log(1 - alpha) * (math.erf(k / math.sqrt(2)) - eps * 2 * k / math.sqrt(2 * math.pi))
    return 1 - math.exp(-lam)


def test_the_field_is_the_density_maths_on_its_derived_peaks():
    torch.manual_seed(3)
    f = GaussianField([[-1.0] * 3, [1.0] * 3], n_init=300, sh_degree=2).to(torch.float64)
    f.active_sh_degree = 2
    with torch.no_grad():
        f.sh_rest.normal_(0, 0.2)
        f.quats.normal_()
    p = f.density_params()
    assert isinstance(p, GaussianParams) and p.sh_degree == 2
    alpha = torch.sigmoid(f.opacity_logits).clamp_max(0.99)
    geo = torch.exp(f.log_scales).prod(-1) ** (1 / 3)
    torch.testing.assert_close(p.opacities, -torch.log1p(-alpha) / (math.sqrt(2 * math.pi) * geo))
    x = torch.rand(400, 3, dtype=torch.float64) * 2 - 1
    d = torch.nn.functional.normalize(torch.randn(400, 3, dtype=torch.float64), dim=-1)
    sigma, rgb = f(x, d)
    want_sigma, want_rgb = point_radiance(p, x, d)
    torch.testing.assert_close(sigma, want_sigma, rtol=0, atol=0)
    torch.testing.assert_close(rgb, want_rgb, rtol=0, atol=0)
    torch.testing.assert_close(f.density(x), point_density(p, x), rtol=0, atol=0)
    # colours are the splat's: SH + 0.5 clamped to [0, 1], where a Gaussian covers the point
    assert bool(((rgb >= 0) & (rgb <= 1)).all()) and bool((sigma > 0).any())
    assert isinstance(f, ExactOpticalDepth)
    rays = Rays(
        torch.tensor([[0.0, -3.0, 0.0]] * 2, dtype=torch.float64),
        torch.tensor([[0.0, 1.0, 0.0], [0.1, 0.995, 0.0]], dtype=torch.float64),
    )
    rays = Rays(rays.origins, torch.nn.functional.normalize(rays.directions, dim=-1))
    t = torch.linspace(0, 6, 7, dtype=torch.float64).repeat(2, 1)
    torch.testing.assert_close(f.optical_depth(rays, t), optical_depth(p, rays, t))
    torch.testing.assert_close(f.optical_depth_along(rays)(t), optical_depth(p, rays, t))


@pytest.mark.parametrize("alpha", [0.3, 0.9])
def test_a_centre_ray_has_the_splat_opacity_by_quadrature_and_exactly(alpha):
    """An isotropic Gaussian of opacity α: the centre ray's opacity is 1 − (1 − α)^c, c the
    truncated share of the line integral, by fine quadrature and by exact opacity inversion; a
    ray that misses the 3σ sphere sees nothing, and ray_bounds puts it at near == far."""
    f = one_gaussian(0.1, alpha)
    o = torch.tensor([[0.0, -2.0, 0.0], [0.0, -2.0, 0.31]], dtype=torch.float64)
    d = torch.tensor([[0.0, 1.0, 0.0]] * 2, dtype=torch.float64)
    rays, near, far = (
        Rays(o, d),
        torch.full((2,), 0.5, dtype=torch.float64),
        torch.full((2,), 3.5, dtype=torch.float64),
    )
    lo, hi = f.ray_bounds(rays, near, far)
    torch.testing.assert_close(lo[0], torch.tensor(1.7, dtype=torch.float64))
    torch.testing.assert_close(hi[0], torch.tensor(2.3, dtype=torch.float64))
    assert lo[1] == hi[1]
    want = centre_ray_opacity(alpha)
    with torch.no_grad():
        quad = Quadrature(n_samples=4000).render(f, rays, near, far, train=False)
        exact = OursUnbiased(n_samples=8).render(f, rays, near, far, train=False)
    assert quad.opacity[0].item() == pytest.approx(want, abs=2e-4)
    assert exact.opacity[0].item() == pytest.approx(want, abs=1e-9)
    assert exact.extras["exact_opacity"] is True
    assert quad.opacity[1].item() == exact.opacity[1].item() == 0.0
    # the colour is the Gaussian's (SH DC 0.3 → 0.3 · Y00 + 0.5), composited by its opacity
    rgb = (0.3 * 0.28209479177387814 + 0.5) * want
    torch.testing.assert_close(exact.rgb[0], torch.full((3,), rgb, dtype=torch.float64))


def test_ray_training_accumulates_world_gradients_and_densifies_by_them():
    torch.manual_seed(0)
    f = GaussianField(
        [[-1.0] * 3, [1.0] * 3],
        n_init=1000,
        sh_degree=0,
        densify_every=0.1,
        densify_from=0.0,
        grad_threshold_world=1e-30,
    )
    opt = make_optimizer(f, 1e-3)
    o = torch.tensor([0.8, -3.0, 0.8]) + 0.1 * torch.rand(64, 3) * torch.tensor([1.0, 0, 1.0])
    rays = Rays(o, torch.tensor([[0.0, 1.0, 0.0]]).repeat(64, 1))
    near, far = torch.full((64,), 1.0), torch.full((64,), 5.0)
    out = OursUnbiased(n_samples=4).render(f, rays, near, far, train=True)
    (out.rgb - 0.2).square().mean().backward()
    opt.step()
    touched = f.means.grad.norm(dim=-1) > 0
    assert 0 < int(touched.sum()) < f.n_gaussians  # rays in a corner: most Gaussians untouched
    f._accumulate()
    assert f.world_stats
    torch.testing.assert_close(f.grad_accum[touched], f.means.grad.norm(dim=-1)[touched])
    assert bool((f.grad_count == touched.float()).all())
    n = f.n_gaussians
    f.densify_and_prune(prune_large=False)
    # at a threshold of 1e-30 every touched Gaussian is hot and no other: a small one is
    # cloned (+1), a large one split in two (+1)
    assert f.n_gaussians == n + int(touched.sum())


def test_a_render_finds_the_ray_gaussian_pairs_once_and_never_reuses_a_stale_graph():
    torch.manual_seed(1)
    f = GaussianField([[-1.0] * 3, [1.0] * 3], n_init=100, sh_degree=0)
    o = torch.tensor([[0.0, -3.0, 0.0]]).repeat(8, 1) + 0.3 * torch.randn(8, 3)
    rays = Rays(o, torch.tensor([[0.0, 1.0, 0.0]]).repeat(8, 1))
    near, far = torch.full((8,), 1.0), torch.full((8,), 5.0)
    f.ray_bounds(rays, near, far)
    first = f.optical_depth_along(rays)  # the one ray_bounds built
    assert f._along_cache is None  # handed out once
    second = f.optical_depth_along(rays)
    assert second is not first
    f.ray_bounds(rays, near, far)
    with torch.no_grad():
        f.means.add_(0.01)  # an optimiser step: the parameters changed
    third = f.optical_depth_along(rays)
    torch.testing.assert_close(third.params.means, f.means)
    # the same integral either way, and gradients flow through the shared one
    t = torch.linspace(0.5, 5.0, 6).repeat(8, 1)
    f.ray_bounds(rays, near, far)
    shared = f.optical_depth_along(rays)(t)
    torch.testing.assert_close(shared, f.optical_depth(rays, t), rtol=0, atol=0)
    shared.sum().backward()
    assert f.means.grad is not None and bool(f.means.grad.abs().sum() > 0)


def test_a_field_with_a_pending_pair_search_copies_without_it():
    """quadrature calls ray_bounds alone, so the pair search stays cached; the harness's
    deepcopy of the field (the anytime curve's snapshot, the FLOP count) must still work."""
    import copy

    torch.manual_seed(2)
    f = GaussianField([[-1.0] * 3, [1.0] * 3], n_init=50, sh_degree=0)
    rays = Rays(torch.tensor([[0.0, -3.0, 0.0]]).repeat(4, 1), torch.tensor([[0.0, 1.0, 0.0]] * 4))
    near, far = torch.full((4,), 1.0), torch.full((4,), 5.0)
    Quadrature(n_samples=8).render(f, rays, near, far, train=True)
    assert f._along_cache is not None
    g = copy.deepcopy(f)
    assert g._along_cache is None and f._along_cache is not None
    torch.testing.assert_close(g.means, f.means)
    x = torch.rand(20, 3) * 2 - 1
    torch.testing.assert_close(g.density(x), f.density(x))
