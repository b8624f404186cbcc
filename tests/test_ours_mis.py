"""ours_mis: the value of ours_unbiased, a density gradient that converges (issue 12).

Analytic references: the closed-form colour and Jacobian of the 1D profiles
(``Volume1DField.exact``), and the analytic gap term ΔJ (``bench.oned.gap_correction``).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nvsbench.bench.oned.study import _jacobians, gap_correction
from nvsbench.methods.fields.volume1d import Volume1DField
from nvsbench.methods.integrators.opacity_inversion import OursUnbiased
from nvsbench.methods.integrators.ours_mis import OursMIS, mis_density_path, mis_weights

SEEDS = 50  # seeds of the unbiasedness test (issue 12 asks for >= 50)
N_BIAS = 32  # colour evaluations per ray in the unbiasedness test
Z_MAX = 3.0  # |mean - exact| / standard error allowed per Jacobian entry


def _density_jacobian(field, integrator, seed, train=True):
    rays, near, far = field.canonical_rays(1)
    gen = torch.Generator().manual_seed(seed)
    out = integrator.render(field, rays, near, far, train=train, generator=gen)
    return _jacobians(out.rgb[0], [field.sigma])[0], out


def _exact_jacobian(field):
    c, _, _ = field.exact()
    return _jacobians(c, [field.sigma])[0]


def _z_scores(field, integrator):
    """|mean_s J_s - J_exact| / SE per entry ``[3, K]`` over SEEDS seeds (SE floored at the
    float64 noise of an entry that is the same on every seed)."""
    js = np.stack([_density_jacobian(field, integrator, s)[0] for s in range(SEEDS)])
    j = _exact_jacobian(field)
    se = js.std(0, ddof=1) / np.sqrt(SEEDS)
    se = np.maximum(se, 1e-9 * (1.0 + np.abs(j)))
    return np.abs(js.mean(0) - j) / se


@pytest.mark.parametrize("profile", ["wall", "glass"])
def test_mean_density_gradient_within_3_se_and_plain_estimator_fails(profile):
    field = Volume1DField(profile=profile)
    z_mis = _z_scores(field, OursMIS(N_BIAS))
    assert z_mis.max() < Z_MAX, z_mis.round(2)
    # The plain estimator's bias is many standard errors on the same test.
    z_plain = _z_scores(field, OursUnbiased(N_BIAS))
    assert z_plain.max() > 10 * Z_MAX, z_plain.round(2)


@pytest.mark.parametrize("profile", ["fog", "wall", "glass"])
def test_density_gradient_error_falls_with_n(profile):
    field = Volume1DField(profile=profile)
    j = _exact_jacobian(field)
    err = {}
    for n in (8, 128):
        e = [_density_jacobian(field, OursMIS(n), s)[0] - j for s in range(10)]
        err[n] = np.mean([np.linalg.norm(d) for d in e]) / np.linalg.norm(j)
    assert err[128] < 0.25 * err[8], err
    assert err[128] < 0.06, err


@pytest.mark.parametrize("use_exact", [None, False])
@pytest.mark.parametrize("profile", ["fog", "glass"])
def test_value_is_ours_unbiased_for_the_same_random_numbers(profile, use_exact):
    field = Volume1DField(profile=profile)
    rays, near, far = field.canonical_rays(2)
    mis = OursMIS(16, n_density=20, use_exact=use_exact)
    assert (mis.n_quantile, mis.n_uniform) == (12, 4)
    plain = OursUnbiased(12, n_density=20, use_exact=use_exact)
    for seed in range(3):
        a = mis.render(
            field, rays, near, far, train=True, generator=torch.Generator().manual_seed(seed)
        )
        b = plain.render(
            field, rays, near, far, train=True, generator=torch.Generator().manual_seed(seed)
        )
        torch.testing.assert_close(a.rgb, b.rgb, rtol=0, atol=1e-14)
        torch.testing.assert_close(a.depth, b.depth, rtol=0, atol=1e-14)
        torch.testing.assert_close(a.opacity, b.opacity, rtol=0, atol=0)
        # Every ray gets its uniform samples (20 jittered knots can miss glass: an empty ray).
        assert a.color_evals == 2 * 16
    # Without gradients all N colour evaluations are quantiles: exactly ours_unbiased(N).
    with torch.no_grad():
        a = mis.render(
            field, rays, near, far, train=True, generator=torch.Generator().manual_seed(7)
        )
        b = OursUnbiased(16, n_density=20, use_exact=use_exact).render(
            field, rays, near, far, train=True, generator=torch.Generator().manual_seed(7)
        )
    torch.testing.assert_close(a.rgb, b.rgb, rtol=0, atol=0)


@pytest.mark.parametrize("profile", ["wall", "glass"])
def test_gap_correction_completes_the_plain_jacobian(profile):
    field = Volume1DField(profile=profile)
    j = _exact_jacobian(field)
    dj = gap_correction(field.t_knots, field.sigma, field.rgb)
    # The wall's front ramp starts at σ = 0, where the plain estimator's own 1/σ makes its
    # discretisation error fall as N^-1/2 (1.1e-3 at N = 1e4): it reaches 1e-3 at N = 4e4.
    n = 10_000 if profile == "glass" else 40_000
    j_plain = _density_jacobian(field, OursUnbiased(n), 0, train=False)[0]
    rel_plain = np.linalg.norm(j_plain - j) / np.linalg.norm(j)
    rel = np.linalg.norm(j_plain + dj - j) / np.linalg.norm(j)
    assert rel_plain > 0.9  # the bias ΔJ removes
    assert rel < (1e-6 if profile == "glass" else 1e-3), rel


def test_gap_correction_is_zero_without_gaps():
    field = Volume1DField(profile="fog")
    assert np.abs(gap_correction(field.t_knots, field.sigma, field.rgb)).max() == 0.0


def test_mis_weights_and_density_path_by_hand():
    w = mis_weights(torch.tensor([[0.0, 0.5]]), torch.tensor([4.0]), 3, 1)
    torch.testing.assert_close(w, torch.tensor([[4.0, 4.0 / 7.0]]))  # L / (n_q L p/y + M)
    torch.testing.assert_close(
        mis_weights(torch.tensor([[2.0]]), torch.zeros(1), 3, 1), torch.zeros(1, 1)
    )
    with pytest.raises(ValueError, match="n_uniform"):
        mis_weights(torch.zeros(1, 2), torch.ones(1), 3, 0)
    # S_d's gradient is Σ w (v - b) ∇p + b ∇y_max, for p = θ·[1, 2], y_max = θ.
    theta = torch.tensor(0.3, dtype=torch.float64, requires_grad=True)
    p = theta * torch.tensor([[1.0, 2.0]], dtype=torch.float64)
    v = torch.tensor([[[1.0], [3.0]]], dtype=torch.float64)
    w = torch.tensor([[0.5, 0.25]], dtype=torch.float64)
    b = torch.tensor([[2.0]], dtype=torch.float64)
    s = mis_density_path(v, p, w, theta[None], b)
    (g,) = torch.autograd.grad(s.sum(), theta)
    assert abs(g.item() - (0.5 * (1 - 2) * 1 + 0.25 * (3 - 2) * 2 + 2.0)) < 1e-12


def test_uniform_samples_give_an_empty_ray_a_density_gradient():
    # σ = 0 everywhere: y_max = 0, no colour value, yet ∂C/∂σ_k = ∫ c φ_k dt ≠ 0.
    field = Volume1DField(profile="wall")
    with torch.no_grad():
        field.sigma.zero_()
    j = _exact_jacobian(field)
    js = np.stack([_density_jacobian(field, OursMIS(16), s)[0] for s in range(20)])
    assert np.abs(j).max() > 0.1
    assert np.linalg.norm(js.mean(0) - j) / np.linalg.norm(j) < 0.1
    j_plain = _density_jacobian(field, OursUnbiased(16), 0)[0]
    assert np.abs(j_plain).max() == 0.0


def test_bad_arguments_name_the_input():
    with pytest.raises(ValueError, match="n_samples"):
        OursMIS(1)
    with pytest.raises(ValueError, match="uniform_fraction"):
        OursMIS(8, uniform_fraction=1.0)
    with pytest.raises(ValueError, match="sigma_floor"):
        OursUnbiased(8, sigma_floor=-1.0)
