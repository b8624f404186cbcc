"""Compositing, y-space estimators and the inversion helpers against closed forms worked by hand
with interval lengths other than 1 (where σ·δ and σ/δ, or Σ and mean, would agree)."""

from __future__ import annotations

import math

import pytest
import torch

from nvsbench.methods.integrators.compositing import accumulate, render_weights, stratified_bins
from nvsbench.methods.integrators.estimators import (
    stratified_fractions,
    stratified_in_y,
    trapezoid_fractions,
    trapezoid_in_y,
)
from nvsbench.methods.integrators.inversion import (
    SIGMA_FLOOR,
    attach_ift_gradient,
    levels_to_tau,
    regularised_inverse_density,
)

F64 = torch.float64


def test_render_weights_use_sigma_times_delta():
    # σ = 2, 1, 0.5 over δ = 0.5, 1, 2: every interval has optical depth 1.
    w, trans, alpha = render_weights(
        torch.tensor([2.0, 1.0, 0.5], dtype=F64), torch.tensor([0.5, 1.0, 2.0], dtype=F64)
    )
    a = 1 - math.exp(-1)
    torch.testing.assert_close(alpha, torch.full((3,), a, dtype=F64))
    torch.testing.assert_close(trans, torch.tensor([1, math.exp(-1), math.exp(-2)], dtype=F64))
    torch.testing.assert_close(w, trans * a)
    # σ = 4 over δ = 0.25 then σ = 1 over δ = 3: depths 1 and 3
    w, trans, alpha = render_weights(torch.tensor([[4.0, 1.0]]), torch.tensor([[0.25, 3.0]]))
    torch.testing.assert_close(trans, torch.tensor([[1.0, math.exp(-1)]]))
    torch.testing.assert_close(alpha, torch.tensor([[1 - math.exp(-1), 1 - math.exp(-3)]]))
    # the weights sum to the ray's opacity 1 - e^{-4}
    assert w.sum().item() == pytest.approx(1 - math.exp(-4), rel=1e-6)


def test_accumulate_is_the_weighted_sum():
    w = torch.tensor([[0.2, 0.3, 0.1]])
    v = torch.tensor([[[1.0, 0.0], [0.0, 2.0], [4.0, 1.0]]])
    torch.testing.assert_close(accumulate(w, v), torch.tensor([[0.6, 0.7]]))
    torch.testing.assert_close(accumulate(w), torch.tensor([0.6]))


def test_stratified_bins_split_near_far_evenly():
    near, far = torch.tensor([1.0, 0.0]), torch.tensor([3.0, 4.0])
    s, e, t = stratified_bins(near, far, 4, jitter=False)
    torch.testing.assert_close(s, torch.tensor([[1.0, 1.5, 2.0, 2.5], [0.0, 1.0, 2.0, 3.0]]))
    torch.testing.assert_close(e, torch.tensor([[1.5, 2.0, 2.5, 3.0], [1.0, 2.0, 3.0, 4.0]]))
    torch.testing.assert_close(t, (s + e) / 2)
    g = torch.Generator().manual_seed(0)
    s, e, t = stratified_bins(torch.ones(500), torch.full((500,), 3.0), 2, jitter=True, generator=g)
    assert bool(((t >= s) & (t < e)).all())
    assert (t - s).mean().item() == pytest.approx(0.5, abs=0.05)  # uniform in bins of 1
    assert torch.unique(t).numel() == t.numel()  # jittered: no two alike
    with pytest.raises(ValueError, match="n_samples must be >= 1"):
        stratified_bins(near, far, 0, jitter=False)
    assert stratified_bins(near, far, 1, jitter=False)[2].tolist() == [[2.0], [2.0]]


def test_estimators_on_uneven_levels():
    # ∫_0^{0.8} (1 + 2y) dy = 0.8 + 0.64 = 1.44: the trapezoid is exact for a linear integrand
    y = torch.tensor([[0.0, 0.1, 0.5, 0.8]], dtype=F64)
    v = torch.stack([1 + 2 * y, 3 * torch.ones_like(y)], -1)
    torch.testing.assert_close(trapezoid_in_y(y, v), torch.tensor([[1.44, 2.4]], dtype=F64))
    # midpoints of uneven strata: also exact for a linear integrand
    e = torch.tensor([[0.0, 0.2, 0.8]], dtype=F64)
    mid = (e[:, 1:] + e[:, :-1]) / 2
    torch.testing.assert_close(
        stratified_in_y(e, (1 + 2 * mid)[..., None]), torch.tensor([[1.44]], dtype=F64)
    )
    with pytest.raises(ValueError, match=r"\[n_rays, n \+ 1\]"):
        stratified_in_y(y, v)  # y has n, not n + 1, levels
    with pytest.raises(ValueError, match=r"y must be \[n_rays, n\] "):
        trapezoid_in_y(e, v)
    with pytest.raises(ValueError, match="trapezoid_in_y"):
        trapezoid_in_y(y[0], v)


def test_fractions():
    torch.testing.assert_close(trapezoid_fractions(2, 3), torch.tensor([[0, 0.5, 1]] * 2))
    assert trapezoid_fractions(1, 2).tolist() == [[0.0, 1.0]]
    with pytest.raises(ValueError, match="n >= 2"):
        trapezoid_fractions(1, 1)
    edges, levels = stratified_fractions(2, 4, jitter=False)
    torch.testing.assert_close(edges, torch.tensor([[0, 0.25, 0.5, 0.75, 1]] * 2))
    torch.testing.assert_close(levels, torch.tensor([[0.125, 0.375, 0.625, 0.875]] * 2))
    assert stratified_fractions(1, 1, jitter=False)[0].tolist() == [[0.0, 1.0]]
    with pytest.raises(ValueError, match="n >= 1"):
        stratified_fractions(1, 0, jitter=False)


def test_levels_to_tau_closed_form():
    # Λ_f = ln 4: O(far) = 3/4; frac 2/3 is y = 1/2, τ = ln 2; frac 1 is τ = Λ_f; frac 0 is 0
    lam = torch.tensor([math.log(4.0)], dtype=F64)
    tau = levels_to_tau(torch.tensor([[0.0, 2 / 3, 1.0]], dtype=F64), lam)
    torch.testing.assert_close(tau, torch.tensor([[0.0, math.log(2.0), math.log(4.0)]], dtype=F64))
    # underflow branch (frac 1 on a ray of Λ_f = 800 in float64): τ = Λ_f there, the rest exact
    tau = levels_to_tau(torch.tensor([[1.0, 0.5]], dtype=F64), torch.tensor([800.0], dtype=F64))
    torch.testing.assert_close(tau, torch.tensor([[800.0, math.log(2.0)]], dtype=F64))
    with pytest.raises(ValueError, match="frac must be"):
        levels_to_tau(torch.zeros(3), torch.zeros(3))
    with pytest.raises(ValueError, match="frac must be"):
        levels_to_tau(torch.zeros(2, 3), torch.zeros(3))


def test_regularised_inverse_density_and_the_ift_gradient():
    f = SIGMA_FLOOR
    s = torch.tensor([0.0, f / 4, f, 4 * f, 8.0], dtype=F64)
    torch.testing.assert_close(
        regularised_inverse_density(s),
        torch.tensor([0.0, 0.25 / f, 1 / f, 0.25 / f, 0.125], dtype=F64),
    )
    assert regularised_inverse_density(torch.tensor([0.5]), floor=1.0).item() == 0.5
    # Λ(t; a, b) = a·t with target τ = b: t = b / a; at a = 2, b = 3: ∂t/∂a = -3/4, ∂t/∂b = 1/2
    a = torch.tensor(2.0, dtype=F64, requires_grad=True)
    b = torch.tensor(3.0, dtype=F64, requires_grad=True)
    t0 = torch.tensor([[1.5]], dtype=F64)
    t = attach_ift_gradient(
        t0, a * t0, b * torch.ones(1, 1, dtype=F64), a.detach() * torch.ones(1, 1)
    )
    assert t.item() == 1.5
    ga, gb = torch.autograd.grad(t.sum(), (a, b))
    assert (ga.item(), gb.item()) == pytest.approx((-0.75, 0.5))
    with pytest.raises(ValueError, match="must match"):
        attach_ift_gradient(t0, t0, t0, torch.ones(2))
