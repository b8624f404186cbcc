"""MLP fields: NeRF (with its density activations), NeRF-SH, Fourier features + square."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from nvsbench.methods.encodings.sh import sh_basis
from nvsbench.methods.fields.fourier import (
    SINC_TAYLOR_BELOW,
    FourierSquare,
    half_space_grid,
    integral_cos,
    sinc,
)
from nvsbench.methods.fields.nerf import NeRF
from nvsbench.methods.fields.nerf_sh import NeRFSH
from nvsbench.methods.networks import MLPTrunk
from nvsbench.methods.numerics.activations import (
    DENSITY_ACTIVATIONS,
    TRUNC_EXP_GRAD_CLAMP,
    trunc_exp,
)
from nvsbench.methods.rays import Rays

AABB = [[-1.0, -1.5, -0.5], [1.0, 0.5, 1.5]]  # deliberately not the unit cube
SMALL = dict(n_layers=3, width=32, skips=(1,), pos_frequencies=4)


def _points(shape, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    lo, hi = torch.tensor(AABB, dtype=dtype)
    x = lo + (hi - lo) * torch.rand(*shape, 3, generator=g, dtype=dtype)
    d = torch.nn.functional.normalize(torch.randn(*shape, 3, generator=g, dtype=dtype), dim=-1)
    return x, d


def _fields():
    yield "nerf_relu", NeRF(AABB, **SMALL, dir_frequencies=2, color_width=16)
    for act in DENSITY_ACTIVATIONS:
        yield (
            f"nerf_{act}",
            NeRF(
                AABB,
                **SMALL,
                dir_frequencies=2,
                color_width=16,
                density_activation=act,
                density_bias=-0.5,
            ),
        )
    yield "nerf_sh", NeRFSH(AABB, **SMALL, sh_degree=2)
    yield "fourier_gauss", FourierSquare(AABB, n_features=8, color_width=16)
    yield "fourier_grid", FourierSquare(AABB, frequencies="grid", grid_max=1, color_width=16)


@pytest.mark.parametrize("name,field", list(_fields()))
def test_shapes_ranges_density_nonnegative(name, field):
    torch.manual_seed(0)
    x, d = _points((2, 5, 7))
    sigma, rgb = field(x, d)
    assert sigma.shape == (2, 5, 7) and rgb.shape == (2, 5, 7, 3), name
    assert bool((sigma >= 0).all()) and bool(torch.isfinite(sigma).all()), name
    assert bool(((rgb >= 0) & (rgb <= 1)).all()), name
    torch.testing.assert_close(field.density(x), sigma)  # density() is forward's σ
    (sigma.sum() + rgb.sum()).backward()
    assert all(p.grad is not None for p in field.parameters() if p.requires_grad), name
    with pytest.raises(ValueError, match=r"\[\.\.\., 3\]"):
        field.density(torch.zeros(4, 2))
    with pytest.raises(ValueError, match="must match"):
        field(x, d[..., :1, :])


@pytest.mark.parametrize("name,field", list(_fields()))
def test_points_are_normalised_by_the_aabb(name, field):
    """Shifting the box and the points together leaves σ and rgb unchanged."""
    x, d = _points((20,))
    s0, c0 = field(x, d)
    shift = torch.tensor([3.0, -2.0, 0.5])
    field.aabb += shift
    s1, c1 = field(x + shift, d)
    torch.testing.assert_close(s1, s0, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(c1, c0, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("skips", [(), (0,), (1,), (0, 2)])
def test_trunk_fused_matches_concatenation_reference(skips):
    trunk = MLPTrunk(in_dim=9, n_layers=4, width=16, skips=skips).double()
    enc = torch.randn(30, 9, dtype=torch.float64)
    torch.testing.assert_close(trunk(enc), trunk.forward_reference(enc))
    g_fast = torch.autograd.grad(trunk(enc).square().sum(), list(trunk.parameters()))
    g_ref = torch.autograd.grad(
        trunk.forward_reference(enc).square().sum(), list(trunk.parameters())
    )
    for a, b in zip(g_fast, g_ref, strict=True):
        torch.testing.assert_close(a, b)
    with pytest.raises(ValueError, match="skips"):
        MLPTrunk(9, 4, 16, skips=(3,))


def test_nerf_folded_heads_match_reference():
    torch.manual_seed(1)
    fast = NeRF(AABB, **SMALL, fold_feature_layer=True).double()
    ref = NeRF(AABB, **SMALL, fold_feature_layer=False).double()
    ref.load_state_dict(fast.state_dict())
    x, d = _points((40,), dtype=torch.float64)
    sf, cf = fast(x, d)
    sr, cr = ref(x, d)
    torch.testing.assert_close(sf, sr)
    torch.testing.assert_close(cf, cr)
    loss_f = sf.sum() + cf.square().sum()
    loss_r = sr.sum() + cr.square().sum()
    for a, b in zip(
        torch.autograd.grad(loss_f, list(fast.parameters())),
        torch.autograd.grad(loss_r, list(ref.parameters())),
        strict=True,
    ):
        torch.testing.assert_close(a, b)


def test_nerf_colour_depends_on_direction_density_does_not():
    torch.manual_seed(2)
    f = NeRF(AABB, **SMALL)
    x, d = _points((16,))
    s1, c1 = f(x, d)
    s2, c2 = f(x, -d)
    torch.testing.assert_close(s1, s2)
    assert (c1 - c2).abs().max() > 1e-4


def test_density_activations():
    x = torch.linspace(-3, 3, 13)
    torch.testing.assert_close(DENSITY_ACTIVATIONS["square"](x), x * x)
    torch.testing.assert_close(DENSITY_ACTIVATIONS["relu"](x), x.clamp(min=0))
    torch.testing.assert_close(DENSITY_ACTIVATIONS["trunc_exp"](x), x.exp())
    xg = torch.linspace(-3, 3, 7, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(trunc_exp, (xg,))
    big = torch.tensor([TRUNC_EXP_GRAD_CLAMP + 5.0], dtype=torch.float64, requires_grad=True)
    trunc_exp(big).backward()
    torch.testing.assert_close(
        big.grad, torch.exp(torch.tensor([TRUNC_EXP_GRAD_CLAMP], dtype=torch.float64))
    )
    with pytest.raises(ValueError, match="choices"):
        NeRF(AABB, density_activation="tanh")


# -- NeRF-SH ---------------------------------------------------------------------------------
@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_nerf_sh_colour_is_sigmoid_of_sh_sum(degree):
    torch.manual_seed(3)
    f = NeRFSH(AABB, **SMALL, sh_degree=degree).double()
    x, d = _points((25,), dtype=torch.float64)
    sigma, rgb = f(x, d)
    raw_sigma, k = f.sh_coefficients(x)
    assert k.shape == (25, 3, (degree + 1) ** 2)
    y = sh_basis(d, degree)
    manual = torch.sigmoid(torch.stack([(k[:, c] * y).sum(-1) for c in range(3)], -1))
    torch.testing.assert_close(rgb, manual, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(sigma, torch.relu(raw_sigma))
    # The MLP never sees d: the coefficients (and σ) are the same for any direction.
    s2, rgb2 = f(x, -d)
    torch.testing.assert_close(s2, sigma)
    if degree == 0:
        torch.testing.assert_close(rgb2, rgb)  # Y_0^0 is constant
    else:
        # Odd-l terms flip sign under d -> -d, even-l terms do not.
        parity = torch.tensor(
            [(-1.0) ** math.isqrt(i) for i in range(y.shape[-1])], dtype=torch.float64
        )
        manual2 = torch.sigmoid((k * (y * parity)[:, None, :]).sum(-1))
        torch.testing.assert_close(rgb2, manual2, rtol=1e-12, atol=1e-12)


# -- Fourier features + square ---------------------------------------------------------------
GL_NODES, GL_PANELS = 20, 400  # composite Gauss–Legendre: converged far below 1e-6 here
OPTICAL_DEPTH_RTOL = 1e-6


def _numerical_optical_depth(field, rays, t):
    x, w = np.polynomial.legendre.leggauss(GL_NODES)
    x, w = torch.tensor(x, dtype=t.dtype), torch.tensor(w, dtype=t.dtype)
    edges = torch.linspace(0, 1, GL_PANELS + 1, dtype=t.dtype)
    s = (edges[:-1, None] + (x[None] + 1) / (2 * GL_PANELS)).reshape(-1)
    ws = (w[None].expand(GL_PANELS, GL_NODES) / (2 * GL_PANELS)).reshape(-1)
    n, m = t.shape
    pts = rays.at((t[..., None] * s).reshape(n, -1))
    sig = field.density(pts).reshape(n, m, -1)
    return (sig * ws).sum(-1) * t


def _rays(n, seed, dtype=torch.float64, axis_aligned=0):
    g = torch.Generator().manual_seed(seed)
    o = 2.5 * torch.randn(n, 3, generator=g, dtype=dtype)
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=dtype), dim=-1)
    eye = torch.eye(3, dtype=dtype)
    for k in range(axis_aligned):  # a_i - a_j = 0 exactly for grid frequencies ⊥ d
        d[k] = eye[k % 3]
    return Rays(o, d)


@pytest.mark.parametrize("mode", ["gaussian", "grid"])
def test_fourier_optical_depth_matches_numerical_integration(mode):
    torch.manual_seed(4)
    f = FourierSquare(AABB, n_features=12, frequencies=mode, grid_max=1, freq_std=3.0).double()
    with torch.no_grad():
        f.w.mul_(3.0)  # a denser field than at init
    rays = _rays(7, seed=5, axis_aligned=3 if mode == "grid" else 0)
    t = torch.cat(
        [torch.zeros(7, 1, dtype=torch.float64), 4 * torch.rand(7, 5, dtype=torch.float64)], -1
    )
    lam = f.optical_depth(rays, t)
    ref = _numerical_optical_depth(f, rays, t)
    assert lam.shape == (7, 6)
    torch.testing.assert_close(lam[:, 0], torch.zeros(7, dtype=torch.float64), atol=1e-15, rtol=0)
    rel = ((lam - ref).abs() / ref.abs().clamp(min=1e-300))[:, 1:]
    assert rel.max().item() < OPTICAL_DEPTH_RTOL, rel.max().item()


def test_fourier_optical_depth_derivative_is_density_and_monotone():
    f = FourierSquare(AABB, n_features=10).double()
    rays = _rays(5, seed=6)
    t = torch.linspace(0.0, 5.0, 50, dtype=torch.float64).repeat(5, 1).requires_grad_()
    lam = f.optical_depth(rays, t)
    (dlam,) = torch.autograd.grad(lam.sum(), t)
    torch.testing.assert_close(dlam, f.density(rays.at(t.detach())), rtol=1e-10, atol=1e-12)
    assert bool((lam.diff(dim=-1) >= -1e-12).all())


@pytest.mark.parametrize("mode", ["gaussian", "grid"])
def test_fourier_optical_depth_gradcheck(mode):
    f = FourierSquare(AABB, n_features=4, frequencies=mode, grid_max=1).double()
    rays = _rays(3, seed=7, axis_aligned=1)
    t = (3 * torch.rand(3, 4, dtype=torch.float64)).requires_grad_()
    params = [p for p in (f.w, f.v, f.u) if isinstance(p, torch.nn.Parameter)]
    assert len(params) == (3 if mode == "gaussian" else 2)  # the grid is fixed

    def fn(t, *ps):
        for p, new in zip(params, ps, strict=True):
            p.data = new.detach()
        saved = [
            (name, getattr(f, name))
            for name in ("w", "v", "u")
            if isinstance(getattr(f, name), torch.nn.Parameter)
        ]
        for (name, _), new in zip(saved, ps, strict=True):
            delattr(f, name)
            setattr(f, name, new)
        try:
            return f.optical_depth(rays, t)
        finally:
            for name, p in saved:
                delattr(f, name)
                f.register_parameter(name, p)

    inputs = (t,) + tuple(p.detach().clone().requires_grad_() for p in params)
    assert torch.autograd.gradcheck(fn, inputs)


def test_sinc_is_continuous_and_differentiable_at_the_threshold_and_zero():
    y = torch.tensor(
        [
            0.0,
            1e-8,
            -1e-4,
            SINC_TAYLOR_BELOW * (1 - 1e-12),
            SINC_TAYLOR_BELOW * (1 + 1e-12),
            0.5,
            -3.0,
        ],
        dtype=torch.float64,
    )
    exact = torch.where(y == 0, torch.ones_like(y), torch.sin(y) / y)
    torch.testing.assert_close(sinc(y), exact, rtol=1e-15, atol=1e-16)
    yg = y.clone().requires_grad_()
    (g,) = torch.autograd.grad(sinc(yg).sum(), yg)
    # Reference derivative: the quotient rule away from 0; near 0 (where the quotient rule
    # cancels catastrophically) its series -y/3 + y³/30.
    y_ = torch.where(y.abs() < 1e-3, torch.ones_like(y), y)
    ref = torch.where(
        y.abs() < 1e-3, -y / 3 + y**3 / 30, (y_ * torch.cos(y_) - torch.sin(y_)) / y_**2
    )
    torch.testing.assert_close(g[[0, 1, 2, 5, 6]], ref[[0, 1, 2, 5, 6]], rtol=1e-9, atol=1e-12)
    torch.testing.assert_close(g[3], g[4], rtol=1e-9, atol=0)  # no jump at the switch
    # ∫_0^t cos(b) ds = t cos b at a = 0
    t, b = torch.tensor(2.0, dtype=torch.float64), torch.tensor(0.3, dtype=torch.float64)
    torch.testing.assert_close(
        integral_cos(torch.zeros((), dtype=torch.float64), b, t), t * torch.cos(b)
    )


def test_fourier_grid_and_errors():
    g = half_space_grid(1)
    assert g.shape == (14, 3) and bool((g[0] == 0).all())
    rows = {tuple(r) for r in g[1:].tolist()}
    assert all(tuple(-c for c in r) not in rows for r in rows)  # no ±k duplicates
    f = FourierSquare(AABB, frequencies="grid", grid_max=2)
    assert f.n_features == 63 and "u" not in dict(f.named_parameters())
    fixed = FourierSquare(AABB, n_features=5, learn_frequencies=False)
    assert "u" not in dict(fixed.named_parameters())
    with pytest.raises(ValueError, match="frequencies"):
        FourierSquare(AABB, frequencies="random")
    with pytest.raises(ValueError, match="n_rays"):
        f.optical_depth(_rays(3, 0, dtype=torch.float32), torch.zeros(4, 2))
    groups = f.param_groups(1e-3)
    assert groups[0]["lr"] == pytest.approx(1e-3 * f.density_lr_mult)
    assert sum(len(gr["params"]) for gr in groups) == len(list(f.parameters()))


# -- overfit on the tiny brick scene -----------------------------------------------------------
# Each field must reduce the photometric MSE on lego_brick_32's training rays by a stated factor
# within a few seconds of training: this catches a field that cannot learn (dead density, a
# broken colour head, gradients that do not reach the parameters).
# The networks are smaller than the quick configs (same classes, a quarter of the FLOPs) so each
# test trains in a few seconds; measured drops (seed 0): nerf 6.4x, nerf_sh 6.9x, fourier 3.2-4x.
OVERFIT_MLP = dict(n_layers=3, width=64, skips=(1,), pos_frequencies=6)
OVERFIT = {
    # name: (constructor, steps, batch rays, lr, samples per ray, required loss drop)
    "nerf": (lambda aabb: NeRF(aabb, **OVERFIT_MLP), 60, 128, 5e-3, 32, 3.0),
    "nerf_sh": (lambda aabb: NeRFSH(aabb, **OVERFIT_MLP), 60, 128, 5e-3, 32, 3.0),
    "fourier_square": (lambda aabb: FourierSquare(aabb, color_width=32), 60, 128, 5e-3, 32, 2.0),
}


@pytest.mark.parametrize("name", sorted(OVERFIT))
def test_overfit_lego_brick(name, lego_brick_32):
    from nvsbench.bench.cell.data import rays_from_images
    from nvsbench.bench.cell.train import train_field
    from nvsbench.methods.integrators.quadrature import Quadrature

    make, steps, batch, lr, n_samples, factor = OVERFIT[name]
    tr = lego_brick_32.split("train")
    data = rays_from_images(tr.images, tr.poses, tr.focal, lego_brick_32.aabb)
    torch.manual_seed(0)
    field = make(torch.as_tensor(lego_brick_32.aabb, dtype=torch.float32))
    res = train_field(
        field,
        Quadrature(n_samples),
        data,
        steps=steps,
        batch_rays=batch,
        lr=lr,
        lr_final=lr / 10,
        seed=0,
    )
    first = sum(res.losses[:5]) / 5
    last = sum(res.losses[-10:]) / 10
    assert last * factor < first, f"{name}: loss {first:.4f} -> {last:.4f}, need /{factor}"


# -- every field with every integrator ---------------------------------------------------------
INTEGRATOR_CONFIGS = sorted(
    p.stem
    for p in (Path(__file__).resolve().parent.parent / "configs" / "integrator").glob("*.yaml")
)


@pytest.mark.parametrize("integrator", INTEGRATOR_CONFIGS)
@pytest.mark.parametrize("name", ["nerf", "nerf_sh", "fourier_square"])
def test_field_renders_and_backpropagates_with_integrator(name, integrator):
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(
        Path(__file__).resolve().parent.parent / "configs" / "integrator" / f"{integrator}.yaml"
    )
    integ = instantiate(cfg.impl)
    if integ.renders_images:
        pytest.skip(f"{integrator} needs a field with Gaussians to splat (a capability these lack)")
    torch.manual_seed(5)
    field = {
        "nerf": lambda: NeRF(AABB, **SMALL),
        "nerf_sh": lambda: NeRFSH(AABB, **SMALL),
        "fourier_square": lambda: FourierSquare(AABB, n_features=6, color_width=16),
    }[name]()
    n = 6
    o = torch.tensor([[0.0, -0.5, 4.0]]).repeat(n, 1)
    d = torch.nn.functional.normalize(
        torch.randn(n, 3) * 0.1 + torch.tensor([0.0, 0.0, -1.0]), dim=-1
    )
    near, far = torch.full((n,), 2.5), torch.full((n,), 5.5)
    g = torch.Generator().manual_seed(0)
    out = integ.render(field, Rays(o, d), near, far, train=True, generator=g)
    assert out.rgb.shape == (n, 3) and out.opacity.shape == (n,)
    assert bool(torch.isfinite(out.rgb).all()) and bool(torch.isfinite(out.opacity).all())
    assert bool((out.opacity >= -1e-6).all() and (out.opacity <= 1 + 1e-6).all())
    loss = out.rgb.sum() + out.opacity.sum() + sum(a.sum() for a in out.aux_rgb)
    loss.backward()
    grads = [p.grad for p in field.parameters() if p.requires_grad]
    assert all(gr is not None and bool(torch.isfinite(gr).all()) for gr in grads)


def test_fourier_invert_optical_depth_solves_lambda_equals_tau():
    from nvsbench.methods.fields.fourier import INVERT_TAU_TOL

    torch.manual_seed(8)
    f = FourierSquare(AABB, n_features=16).double()
    with torch.no_grad():
        f.w.mul_(3.0)
    n = 24
    rays = _rays(n, seed=9)
    rays = Rays(
        rays.origins, torch.nn.functional.normalize(-rays.origins + 0.3 * rays.directions, dim=-1)
    )
    near = torch.full((n,), 0.5, dtype=torch.float64)
    far = torch.full((n,), 4.5, dtype=torch.float64)
    lam_near = f.optical_depth(rays, near[:, None]).detach()
    lam_far = (f.optical_depth(rays, far[:, None]).detach() - lam_near)[:, 0]
    frac = torch.cat(
        [
            torch.zeros(n, 1, dtype=torch.float64),
            torch.rand(n, 10, dtype=torch.float64),
            torch.ones(n, 1, dtype=torch.float64),
        ],
        -1,
    )
    tau = -torch.log((1 - frac) + frac * torch.exp(-lam_far)[:, None])
    t = f.invert_optical_depth(rays, tau, near, far)
    assert t.shape == tau.shape and not t.requires_grad
    assert bool(((t >= near[:, None]) & (t <= far[:, None])).all())
    resid = (f.optical_depth(rays, t).detach() - lam_near - tau).abs()
    assert resid.max().item() <= 2 * INVERT_TAU_TOL
    torch.testing.assert_close(t[:, 0], near, atol=1e-6, rtol=0)  # τ = 0 -> near
    torch.testing.assert_close(t[:, -1], far, atol=1e-6, rtol=0)  # τ = Λ(far) -> far
