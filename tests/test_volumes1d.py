"""1D volumes: closed forms against independent numerical integration (scipy, float64)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import quad

from nvsbench.methods.fields.base import ExactOpticalDepth
from nvsbench.methods.fields.volume1d import Volume1DField
from nvsbench.scenes.volumes1d import (
    PROFILES,
    SLOPE_SERIES_MAX,
    Profile1D,
    exact_render,
    load_profile,
    opacity_1d,
    optical_depth_1d,
    segment_f,
)

F64 = torch.float64


def _numpy_reference(p: Profile1D):
    """C, opacity and depth by scipy.quad per segment, with Λ from numpy (independent code)."""
    tk, sk, ck = np.array(p.t), np.array(p.sigma), np.array(p.rgb)
    lam_k = np.concatenate([[0.0], np.cumsum(0.5 * (sk[1:] + sk[:-1]) * np.diff(tk))])

    def lam(x):
        i = min(max(np.searchsorted(tk, x, side="right") - 1, 0), len(tk) - 2)
        s = x - tk[i]
        m = (sk[i + 1] - sk[i]) / (tk[i + 1] - tk[i])
        return lam_k[i] + sk[i] * s + 0.5 * m * s * s

    def p_t(x):
        return np.interp(x, tk, sk) * math.exp(-lam(x))

    colour, depth = np.zeros(3), 0.0
    for i in range(len(tk) - 1):
        kw = {"epsabs": 1e-14, "epsrel": 1e-13, "limit": 200}
        for c in range(3):
            colour[c] += quad(
                lambda x, c=c: p_t(x) * np.interp(x, tk, ck[:, c]), tk[i], tk[i + 1], **kw
            )[0]
        depth += quad(lambda x: p_t(x) * x, tk[i], tk[i + 1], **kw)[0]
    return colour, 1.0 - math.exp(-lam_k[-1]), depth


@pytest.mark.parametrize("name", PROFILES)
def test_exact_colour_matches_scipy_quadrature(name):
    p = load_profile(name)
    c, o, d = exact_render(*p.tensors())
    ref_c, ref_o, ref_d = _numpy_reference(p)
    np.testing.assert_allclose(c.numpy(), ref_c, atol=1e-11)
    assert abs(float(o) - ref_o) < 1e-13
    assert abs(float(d) - ref_d) < 1e-10


@pytest.mark.parametrize("name", PROFILES)
def test_optical_depth_matches_fine_trapezoid(name):
    # Trapezoid on a grid that contains the knots is exact for piecewise-linear σ.
    p = load_profile(name)
    t, s, _ = p.tensors()
    grid = np.unique(np.concatenate([np.linspace(p.near, p.far, 200_001), np.array(p.t)]))
    sig = np.interp(grid, np.array(p.t), np.array(p.sigma))
    ref = np.concatenate([[0.0], np.cumsum(0.5 * (sig[1:] + sig[:-1]) * np.diff(grid))])
    lam = optical_depth_1d(t, s, torch.tensor(grid, dtype=F64)).numpy()
    np.testing.assert_allclose(lam, ref, atol=1e-10)
    # From the ray origin: nothing before the first knot, constant after the last.
    before = optical_depth_1d(t, s, torch.tensor([0.0, p.near], dtype=F64))
    after = optical_depth_1d(t, s, torch.tensor([p.far, p.far + 3.0], dtype=F64))
    assert before.tolist() == [0.0, 0.0] and after[0] == after[1]


# quad warns that it cannot certify 1e-14; its result is still at rounding level here.
@pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")
@pytest.mark.parametrize(
    "b_over", [-10.0, -1.0001, -0.9999, -1e-6, 0.0, 1e-6, 0.9999, 1.0001, 10.0]
)
def test_segment_integral_all_regimes(b_over):
    b = b_over * SLOPE_SERIES_MAX
    for a in [0.0, 1e-7, 0.3, 2.0, 7.99, 8.01, 30.0, 200.0]:
        if a + 2 * b < 0:  # σ_b < 0: not a valid segment
            continue
        got = float(segment_f(torch.tensor(a, dtype=F64), torch.tensor(b, dtype=F64)))
        ref = quad(
            lambda u, a=a: math.exp(-a * u - b * u * u),
            0.0,
            1.0,
            epsabs=1e-16,
            epsrel=1e-14,
            limit=200,
        )[0]
        assert abs(got - ref) <= 1e-13 * ref, (a, b, got, ref)
    # Large slopes both ways (closed forms far from the series).
    for a, b in [(0.0, 50.0), (1.0, 300.0), (100.0, -50.0), (60.0, -30.0)]:
        got = float(segment_f(torch.tensor(a, dtype=F64), torch.tensor(b, dtype=F64)))
        ref = quad(
            lambda u, a=a, b=b: math.exp(-a * u - b * u * u),
            0.0,
            1.0,
            epsabs=1e-16,
            epsrel=1e-13,
            points=[0.01, 0.1],
        )[0]
        assert abs(got - ref) <= 1e-12 * ref, (a, b, got, ref)


def test_constant_fog_beer_lambert():
    t = torch.tensor([0.0, 1.0, 2.5], dtype=F64)
    s = torch.full((3,), 0.7, dtype=F64)
    c = torch.tensor([0.2, 0.5, 0.9], dtype=F64).expand(3, 3)
    colour, opacity, depth = exact_render(t, s, c)
    o = 1.0 - math.exp(-0.7 * 2.5)
    np.testing.assert_allclose(colour.numpy(), [0.2 * o, 0.5 * o, 0.9 * o], rtol=1e-14)
    assert abs(float(opacity) - o) < 1e-15
    # ∫_0^L σ e^{-σt} t dt = (1 - e^{-σL}(1 + σL)) / σ
    ref_d = (1.0 - math.exp(-0.7 * 2.5) * (1.0 + 0.7 * 2.5)) / 0.7
    assert abs(float(depth) - ref_d) < 1e-14


def test_profiles_are_what_their_names_say():
    fog, wall, glass = (load_profile(n) for n in ("fog", "wall", "glass"))
    # Fog: homogeneous, the ray sees deep into it, colour varies.
    assert len(set(fog.sigma)) == 1 and fog.sigma[0] > 0
    assert 0.5 < float(exact_render(*fog.tensors())[1]) < 0.95
    assert np.ptp(np.array(fog.rgb), axis=0).max() > 0.3
    # Wall: empty first, then a thin near-opaque slab whose colour changes across it.
    t, s, c = wall.tensors()
    assert float(opacity_1d(t, s, torch.tensor(3.9, dtype=F64))) == 0.0
    assert float(opacity_1d(t, s, torch.tensor(wall.far, dtype=F64))) > 0.9999
    slab = [i for i, v in enumerate(wall.sigma) if v > 0]
    assert wall.t[slab[-1]] - wall.t[slab[0]] < 0.05 * (wall.far - wall.near)
    assert np.abs(np.array(wall.rgb[slab[0]]) - np.array(wall.rgb[slab[-1]])).max() > 0.5
    # Glass: a semi-transparent tinted slab, then an opaque wall.
    t, s, c = glass.tensors()
    o_glass = float(opacity_1d(t, s, torch.tensor(3.5, dtype=F64)))
    assert 0.3 < o_glass < 0.7
    tint = np.array(glass.rgb[2])
    assert tint.max() - tint.min() > 0.4  # coloured, not grey
    assert float(opacity_1d(t, s, torch.tensor(glass.far, dtype=F64))) > 0.9999


def test_profile_validation_names_the_problem():
    with pytest.raises(ValueError, match="increasing"):
        Profile1D("x", (0.0, 0.0), (1.0, 1.0), ((0, 0, 0), (0, 0, 0)))
    with pytest.raises(ValueError, match="sigma"):
        Profile1D("x", (0.0, 1.0), (1.0, -1.0), ((0, 0, 0), (0, 0, 0)))
    with pytest.raises(FileNotFoundError, match="known profiles"):
        load_profile("no_such_profile")


def test_exact_render_gradcheck():
    # Mixed slopes: every regime of segment_f (series, erfcx, Dawson) is on the path.
    t = torch.tensor([0.0, 0.3, 0.5, 1.0, 1.2, 2.0], dtype=F64)
    s = torch.tensor([0.5, 0.5004, 3.0, 1.0, 1.0, 0.2], dtype=F64, requires_grad=True)
    c = torch.rand(6, 3, dtype=F64, generator=torch.Generator().manual_seed(0))
    c.requires_grad_(True)

    def f(s, c):
        colour, opacity, depth = exact_render(t, s, c)
        return torch.cat([colour, opacity[None], depth[None]])

    assert torch.autograd.gradcheck(f, (s, c), eps=1e-7, atol=1e-8)


@pytest.mark.parametrize("name", PROFILES)
def test_field_matches_profile(name):
    field = Volume1DField(profile=name)
    rays, near, far = field.canonical_rays(2)
    t = torch.linspace(field.near - 0.5, field.far + 0.5, 101, dtype=F64)[None].expand(2, -1)
    x = rays.at(t)
    assert torch.allclose(
        field.density(x),
        torch.tensor(
            np.interp(
                t.numpy(),
                np.array(field.profile.t),
                np.array(field.profile.sigma),
                left=0.0,
                right=0.0,
            )
        ),
    )
    lam = field.optical_depth(rays, t)
    assert lam.requires_grad  # differentiable in the knot densities
    assert torch.equal(lam.detach(), optical_depth_1d(field.t_knots, field.sigma.detach(), t))
    # Shifted origin: Λ is measured from the ray origin.
    shifted = rays._replace(origins=rays.origins + torch.tensor([1.0, 0.0, 0.0], dtype=F64))
    lam_s = field.optical_depth(shifted, t - 1.0)
    lam_o = optical_depth_1d(field.t_knots, field.sigma, torch.ones(2, 1, dtype=F64))
    assert torch.allclose(lam_s, lam - lam_o)
    # Closed-form inverse of the field: Λ(t(τ)) = τ.
    tau = torch.rand(2, 50, dtype=F64) * (lam[:, -1:] - 1e-9)
    t_inv = field.invert_optical_depth(rays, tau, near, far)
    assert torch.allclose(field.optical_depth(rays, t_inv).detach(), tau, atol=1e-12)


def test_field_without_closed_form_inverse_inverts_by_bisection():
    """closed_form_inverse=False keeps the capability and swaps the solver: the same t."""
    closed = Volume1DField(profile="wall")
    field = Volume1DField(profile="wall", closed_form_inverse=False)
    assert isinstance(field, ExactOpticalDepth)
    rays, near, far = field.canonical_rays(2)
    tau = torch.tensor([[0.1, 1.0, 3.0], [0.0, 0.5, 2.0]], dtype=torch.float64)
    t_bis = field.optical_depth_along(rays).invert(tau, near, far)
    t_cf = closed.optical_depth_along(rays).invert(tau, near, far)
    torch.testing.assert_close(t_bis, t_cf, atol=1e-8, rtol=0)
