"""Pure integrator functions: compositing, inverse-CDF sampling, inversion, y-space estimators,
and the implicit-function gradient."""

from __future__ import annotations

import math

import pytest
import torch

from nvsbench.methods.fields.volume1d import Volume1DField
from nvsbench.methods.integrators.compositing import render_weights
from nvsbench.methods.integrators.estimators import stratified_in_y, trapezoid_in_y
from nvsbench.methods.integrators.hierarchical import midpoint_intervals
from nvsbench.methods.integrators.inversion import SIGMA_FLOOR, attach_ift_gradient, levels_to_tau
from nvsbench.methods.integrators.sampling import sample_pdf
from nvsbench.methods.numerics.bisection import invert_bisection
from nvsbench.methods.numerics.spline import invert_spline, spline_density, spline_optical_depth
from nvsbench.scenes.volumes1d import PROFILES, opacity_1d

F64 = torch.float64


def test_alpha_compositing_hand_computed():
    # Interval optical depths 0, 0, -ln 0.7, -ln 0.2, -ln 0.2: alphas 0, 0, 0.3, 0.8, 0.8.
    tau = torch.tensor([0.0, 0.0, -math.log(0.7), -math.log(0.2), -math.log(0.2)], dtype=F64)
    w, trans, alpha = render_weights(tau, torch.ones(5, dtype=F64))
    torch.testing.assert_close(alpha, torch.tensor([0, 0, 0.3, 0.8, 0.8], dtype=F64))
    torch.testing.assert_close(trans, torch.tensor([1.0, 1.0, 1.0, 0.7, 0.14], dtype=F64))
    torch.testing.assert_close(w, torch.tensor([0, 0, 0.3, 0.56, 0.112], dtype=F64))
    with pytest.raises(ValueError, match="differ"):
        render_weights(torch.ones(3), torch.ones(4))


def test_midpoint_intervals_cover_near_far():
    t = torch.tensor([[1.0, 2.0, 4.0], [0.5, 0.6, 0.7]])
    d = midpoint_intervals(t, torch.tensor([0.0, 0.0]), torch.tensor([5.0, 1.0]))
    torch.testing.assert_close(d, torch.tensor([[1.5, 1.5, 2.0], [0.55, 0.1, 0.35]]))


def test_sample_pdf_deterministic_in_bins_and_proportional():
    edges = torch.tensor([[0.0, 1.0, 2.0, 4.0]]).repeat(2, 1)
    w = torch.tensor([[1.0, 0.0, 3.0], [0.0, 0.0, 0.0]])
    a = sample_pdf(edges, w, 8, jitter=False)
    assert torch.equal(a, sample_pdf(edges, w, 8, jitter=False))
    # Ray 0: 2 of 8 strata in bin [0, 1), none in the empty bin, 6 in [2, 4).
    assert ((a[0] < 1).sum(), ((a[0] >= 1) & (a[0] < 2)).sum(), (a[0] >= 2).sum()) == (2, 0, 6)
    # Ray 1 (no weight): uniform pdf over its bins.
    assert bool((a[1] >= 0).all() and (a[1] <= 4).all())
    g = torch.Generator().manual_seed(0)
    many = sample_pdf(
        edges[:1].expand(2000, -1), w[:1].expand(2000, -1), 4, jitter=True, generator=g
    )
    frac_first = (many < 1).double().mean().item()
    assert abs(frac_first - 0.25) < 0.01  # stratified: only the boundary stratum is random
    inside = many[(many >= 2)]
    assert abs(inside.mean().item() - 3.0) < 0.02  # uniform inside the bin [2, 4)
    assert bool(((many < 1) | (many >= 2)).all())
    assert torch.all(many[:, 1:] >= many[:, :-1])  # sorted


def test_sample_pdf_uniform_when_empty():
    edges = torch.linspace(0, 4, 5)[None]
    t = sample_pdf(edges, torch.zeros(1, 4), 4, jitter=False)
    torch.testing.assert_close(t, torch.tensor([[0.5, 1.5, 2.5, 3.5]]))


@pytest.mark.parametrize("name", PROFILES)
def test_opacity_inversion_round_trip_bisection(name):
    field = Volume1DField(profile=name)
    n_rays = 3
    rays, near, far = field.canonical_rays(n_rays)
    with torch.no_grad():
        lam_far = field.optical_depth(rays, far[:, None])[:, 0]
        y_max = -torch.expm1(-lam_far)
        y = torch.rand(n_rays, 400, dtype=F64, generator=torch.Generator().manual_seed(1))
        y = y * y_max[:, None]
        tau = -torch.log1p(-y)
        t, calls = invert_bisection(lambda t: field.optical_depth(rays, t), tau, near, far)
        o = opacity_1d(field.t_knots, field.sigma, t)
    assert calls > 20
    assert (o - y).abs().max().item() < 1e-6
    # The closed-form inverse agrees.
    t_cf = field.invert_optical_depth(rays, tau, near, far)
    assert (t_cf - t).abs().max().item() < 1e-7


def _random_spline(n_rays, k, seed, zero_fraction=0.4):
    g = torch.Generator().manual_seed(seed)
    kt = torch.sort(torch.rand(n_rays, k, dtype=F64, generator=g) * 4.0, -1).values
    kt[:, 0], kt[:, -1] = 0.0, 4.0
    ks = torch.rand(n_rays, k, dtype=F64, generator=g) * 5.0
    ks[torch.rand(n_rays, k, generator=g) < zero_fraction] = 0.0  # empty stretches
    ks[:, 3] = ks[:, 2] + 1e-9  # a segment with slope ≈ 0
    return kt, ks


def test_spline_inversion_round_trip_and_matches_bisection():
    kt, ks = _random_spline(16, 12, seed=0)
    lam_far = spline_optical_depth(kt, ks, kt[:, -1:])[:, 0]
    frac = torch.rand(16, 300, dtype=F64, generator=torch.Generator().manual_seed(2))
    frac[:, 0], frac[:, 1] = 0.0, 1.0
    tau = levels_to_tau(frac, lam_far)
    t = invert_spline(kt, ks, tau)
    torch.testing.assert_close(spline_optical_depth(kt, ks, t), tau, atol=1e-12, rtol=0)
    t_b, _ = invert_bisection(
        lambda s: spline_optical_depth(kt, ks, s), tau, kt[:, 0], kt[:, -1], tol=1e-12
    )
    # Both solve Λ(t) = τ; where σ ~ 0 at the root (Λ ∝ s²) t is ill-conditioned (Λ rounding
    # 1e-16 moves t by ~1e-8), so positions are compared at 1e-6.
    torch.testing.assert_close(spline_optical_depth(kt, ks, t_b), tau, atol=1e-12, rtol=0)
    assert (t - t_b).abs().max().item() < 1e-6
    # Level 0 lands where density starts (not at the near plane), in both solvers.
    sig_after = spline_density(kt, ks, t[:, :1] + 1e-6)
    assert bool((sig_after > 0).all())
    assert (t[:, 0] - t_b[:, 0]).abs().max().item() < 1e-6


def test_levels_to_tau_finite_for_opaque_rays():
    frac = torch.tensor([[0.0, 0.5, 1.0]], dtype=F64)
    tau = levels_to_tau(frac, torch.tensor([80.0], dtype=F64))  # 1 - e^-80 rounds to 1
    assert torch.isfinite(tau).all() and tau[0, 2].item() == 80.0
    assert abs(tau[0, 1].item() - math.log(2.0)) < 1e-12


@pytest.mark.parametrize(
    "dtype, lam", [(torch.float32, 97.9), (torch.float32, 200.0), (F64, 720.0), (F64, 800.0)]
)
def test_levels_to_tau_where_exp_underflows(dtype, lam):
    # e^-Λ_f is subnormal (97.9, 720) or 0 in this dtype: the level 1 is Λ_f itself, finite,
    # with gradient 1 (a nerf with square density reached Λ_f = 121, and later 97.9, and its
    # training loss became NaN)
    lam_far = torch.tensor([lam], dtype=dtype, requires_grad=True)
    frac = torch.tensor([[0.0, 0.5, 1.0]], dtype=dtype)
    tau = levels_to_tau(frac, lam_far)
    assert tau[0, 2].item() == lam_far.item()
    assert abs(tau[0, 1].item() - math.log(2.0)) < 1e-6
    (grad,) = torch.autograd.grad(tau.sum(), lam_far)
    assert grad.item() == pytest.approx(1.0)  # only the level 1 depends on Λ_f here


def test_opacity_inversion_gradient_finite_on_an_opaque_ray():
    # the integrators end to end, float32: a wall scaled to optical depth 400 (e^-400 is 0)
    from nvsbench.methods.integrators.opacity_inversion import OursTrapezoid, OursUnbiased

    field = Volume1DField(profile="wall", dtype=torch.float32)
    rays, near, far = field.canonical_rays(4)
    lam = field.optical_depth_along(rays)(torch.stack([near, far], -1))
    with torch.no_grad():
        field.sigma.mul_(400.0 / float(lam[0, 1] - lam[0, 0]))
    for integ in (OursTrapezoid(n_samples=8), OursUnbiased(n_samples=8)):
        out = integ.render(
            field, rays, near, far, train=True, generator=torch.Generator().manual_seed(0)
        )
        assert out.opacity.min().item() == 1.0
        (grad,) = torch.autograd.grad(out.rgb.sum() + out.depth.sum(), field.sigma)
        assert torch.isfinite(out.rgb).all() and torch.isfinite(out.depth).all()
        assert torch.isfinite(grad).all() and grad.abs().max() > 0


def test_y_estimators_on_polynomials():
    y = torch.linspace(0, 2, 5, dtype=F64)[None]
    v = torch.stack([y, 3 * y**2], -1)
    got = trapezoid_in_y(y, v)
    torch.testing.assert_close(got[0, 0], torch.tensor(2.0, dtype=F64))  # exact for linear
    assert abs(got[0, 1].item() - 8.0) < 0.3
    edges = torch.linspace(0, 2, 5, dtype=F64)[None]
    mids = 0.5 * (edges[:, 1:] + edges[:, :-1])
    torch.testing.assert_close(
        stratified_in_y(edges, mids[..., None])[0, 0], torch.tensor(2.0, dtype=F64)
    )
    with pytest.raises(ValueError, match="stratified_in_y"):
        stratified_in_y(edges, mids[:, :3, None])


def _spline_inverse_with_ift(knots_sigma, kt, frac):
    lam_far = spline_optical_depth(kt, knots_sigma, kt[:, -1:])[:, 0]
    tau = levels_to_tau(frac, lam_far)
    t0 = invert_spline(kt, knots_sigma, tau)
    return attach_ift_gradient(
        t0, spline_optical_depth(kt, knots_sigma, t0), tau, spline_density(kt, knots_sigma, t0)
    )


def test_ift_gradient_gradcheck():
    g = torch.Generator().manual_seed(3)
    kt = torch.linspace(0.0, 2.0, 7, dtype=F64)[None].repeat(2, 1)
    ks = (torch.rand(2, 7, dtype=F64, generator=g) + 0.5).requires_grad_(True)
    frac = torch.rand(2, 9, dtype=F64, generator=g) * 0.98 + 0.01
    assert torch.autograd.gradcheck(
        lambda s: _spline_inverse_with_ift(s, kt, frac), (ks,), eps=1e-6, atol=1e-7
    )
    # The same gradient through the exact field's optical depth (closed-form inverse, bisection).
    field = Volume1DField(profile="fog")
    rays, near, far = field.canonical_rays(1)
    frac1 = frac[:1]

    def through_field(sigma):
        lam = lambda t: _lam1d(field.t_knots, sigma, t)  # noqa: E731
        lam_far = lam(far[:, None])[:, 0]
        tau = levels_to_tau(frac1, lam_far)
        t0, _ = invert_bisection(lam, tau, near, far, tol=1e-13)
        sig = torch.ones_like(t0) * sigma.detach().mean()  # fog: σ is constant, any knot works
        return attach_ift_gradient(t0, lam(t0), tau, sig)

    s0 = field.sigma.detach().clone().requires_grad_(True)
    # gradcheck perturbs single knots, which makes σ non-constant: compare with an exact
    # derivative instead: t = near + τ/σ for constant σ, so ∂t/∂σ_k is known in closed form.
    t = through_field(s0)
    (gs,) = torch.autograd.grad(t.sum(), s0)
    assert torch.isfinite(gs).all()
    eps = 1e-6
    fd = (through_field((s0 + eps).detach()) - through_field((s0 - eps).detach())) / (2 * eps)
    torch.testing.assert_close(gs.sum(), fd.sum().detach(), atol=1e-6, rtol=1e-6)


def _lam1d(t_knots, sigma, t):
    from nvsbench.scenes.volumes1d import optical_depth_1d

    return optical_depth_1d(t_knots, sigma, t)


def test_ift_gradient_finite_where_density_vanishes():
    # A level that lands where σ = 0 (start of matter after empty space): gradient stays finite,
    # bounded by 1 / SIGMA_FLOOR per unit ∂(Λ - τ)/∂Φ, and exactly 0 where σ = 0.
    kt = torch.tensor([[0.0, 1.0, 1.5, 2.0]], dtype=F64)
    ks = torch.tensor([[0.0, 0.0, 4.0, 4.0]], dtype=F64, requires_grad=True)
    frac = torch.tensor([[0.0, 1e-12, 0.5, 1.0]], dtype=F64)
    t = _spline_inverse_with_ift(ks, kt, frac)
    (g,) = torch.autograd.grad(t.sum(), ks)
    assert torch.isfinite(g).all()
    assert abs(t[0, 0].item() - 1.0) < 1e-12  # level 0 → where density starts
    # Hand check of the bound: Λ - τ changes at most by O(1) per unit knot change here.
    assert g.abs().max().item() <= 10.0 / SIGMA_FLOOR
    t_zero = attach_ift_gradient(
        torch.ones(1, 1, dtype=F64),
        ks.sum() * torch.ones(1, 1),
        torch.zeros(1, 1, dtype=F64),
        torch.zeros(1, 1, dtype=F64),
    )
    (g0,) = torch.autograd.grad(t_zero.sum(), ks)
    assert torch.equal(g0, torch.zeros_like(g0))


def test_bisection_float32_fewer_iterations_same_accuracy_as_dtype_allows():
    kt, ks = _random_spline(8, 10, seed=5)
    kt32, ks32 = kt.float(), ks.float()
    lam_far = spline_optical_depth(kt32, ks32, kt32[:, -1:])[:, 0]
    frac = torch.rand(8, 100, generator=torch.Generator().manual_seed(6))
    tau = levels_to_tau(frac, lam_far)
    t32, calls32 = invert_bisection(
        lambda s: spline_optical_depth(kt32, ks32, s), tau, kt32[:, 0], kt32[:, -1]
    )
    _, calls64 = invert_bisection(
        lambda s: spline_optical_depth(kt, ks, s), tau.double(), kt[:, 0], kt[:, -1]
    )
    assert calls32 < calls64
    y = -torch.expm1(-spline_optical_depth(kt, ks, t32.double()))
    y_target = frac.double() * (-torch.expm1(-lam_far.double()))[:, None]
    assert (y - y_target).abs().max().item() < 1e-5


def test_docstring_examples():
    import doctest

    import nvsbench.methods.integrators.compositing as compositing
    import nvsbench.methods.integrators.estimators as estimators
    import nvsbench.methods.integrators.hierarchical as hierarchical
    import nvsbench.methods.integrators.inversion as inversion
    import nvsbench.methods.integrators.opacity_inversion as opacity_inversion
    import nvsbench.methods.integrators.opacity_sources as opacity_sources
    import nvsbench.methods.integrators.sampling as sampling
    import nvsbench.scenes.volumes1d as volumes1d

    for module in (
        compositing,
        estimators,
        hierarchical,
        inversion,
        opacity_inversion,
        opacity_sources,
        sampling,
        volumes1d,
    ):
        result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert result.failed == 0, module.__name__
