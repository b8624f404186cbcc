"""The fast closed-form Λ of FourierSquare (per-ray bilinear form + sinc-form remainder) against
the direct O(N²) pair sum it replaces, kept here as the slow reference: values, gradients
(float64, gradcheck), and the Newton inverse against bisection on the reference."""

from __future__ import annotations

import pytest
import torch

from nvsbench.methods.fields.fourier import (
    INVERT_TAU_TOL,
    FourierOpticalDepth,
    FourierSquare,
    integral_cos,
)
from nvsbench.methods.numerics.bisection import invert_bisection
from nvsbench.methods.rays import Rays

AABB = [[-1.0, -1.5, -0.5], [1.0, 0.5, 1.5]]  # not the unit cube: the box scale matters
BOX = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]  # the scenes' box
# float64: both forms are exact up to rounding; they differ by a few ulps of Λ's terms.
RTOL_F64 = 1e-10
# float32: the fast form's error against the float64 value may be this many times the
# reference's own float32 error (or that error's typical size, whichever is larger).
F32_ERROR_RATIO = 4.0
BISECTION_TOL_T = 1e-12  # bracket width of the independent inverse (units of t)


def reference_optical_depth(field: FourierSquare, rays: Rays, t: torch.Tensor) -> torch.Tensor:
    """Λ(t) ``[n_rays, n]`` as the direct sum over all Q = N + N(N-1) terms, sinc form."""
    a, b = field.ray_phases(rays)
    w = field.w.to(t.dtype)
    i, j = field._pair_i, field._pair_j
    slope = torch.cat([2 * a, a[:, i] - a[:, j], a[:, i] + a[:, j]], dim=-1)
    offset = torch.cat([2 * b, b[:, i] - b[:, j], b[:, i] + b[:, j]], dim=-1)
    wij = w[i] * w[j]
    coef = torch.cat([0.5 * w * w, wij, wij])
    terms = integral_cos(slope[:, None, :], offset[:, None, :], t[..., None])
    return 0.5 * (w * w).sum() * t + terms @ coef


def _rays(n, seed, dtype=torch.float64, axis_aligned=0, radius=4.0):
    """Rays from a sphere of ``radius`` towards the box (as the scenes' cameras)."""
    g = torch.Generator().manual_seed(seed)
    o = torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=dtype), dim=-1)
    o = radius * o
    d = torch.nn.functional.normalize(
        -o + 0.5 * torch.randn(n, 3, generator=g, dtype=dtype), dim=-1
    )
    eye = torch.eye(3, dtype=dtype)
    for k in range(axis_aligned):  # a_i - a_j = 0 exactly for grid frequencies ⊥ d
        d[k] = eye[k % 3]
    return Rays(o, d)


def _field(mode, n_features, aabb=AABB, dtype=torch.float64, w_scale=3.0):
    torch.manual_seed(1)
    f = FourierSquare(aabb, n_features=n_features, frequencies=mode, grid_max=1, freq_std=4.0)
    f = f.to(dtype)
    with torch.no_grad():
        f.w.mul_(w_scale)  # denser than at init
    return f


CASES = [("gaussian", 15), ("gaussian", 32), ("grid", 0)]


@pytest.mark.parametrize(("mode", "n"), CASES)
def test_fast_optical_depth_equals_reference_float64(mode, n):
    f = _field(mode, n)
    rays = _rays(40, seed=2, axis_aligned=3 if mode == "grid" else 0)
    t = 7.0 * torch.rand(40, 9, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    along = f.optical_depth_along(rays)
    assert isinstance(along, FourierOpticalDepth)
    # Both paths are exercised: some terms in the bilinear form, some in the sinc form.
    assert along.small_ray.numel() > 0 and bool((along.C != 0).any())
    fast, ref = along(t), reference_optical_depth(f, rays, t)
    scale = (f.w * f.w).sum() * t.abs().max()
    torch.testing.assert_close(fast, ref, rtol=RTOL_F64, atol=RTOL_F64 * scale.item())


@pytest.mark.parametrize(("mode", "n"), CASES)
def test_fast_optical_depth_float32_error_is_of_the_reference_size(mode, n):
    f64 = _field(mode, n, aabb=BOX)
    f32 = _field(mode, n, aabb=BOX, dtype=torch.float32)
    rays = _rays(256, seed=4)
    g = torch.Generator().manual_seed(5)
    t = 2.0 + 4.0 * torch.rand(256, 16, dtype=torch.float64, generator=g)  # the box's range
    truth = reference_optical_depth(f64, rays, t)
    rays32 = Rays(rays.origins.float(), rays.directions.float())
    with torch.no_grad():
        err_fast = (f32.optical_depth(rays32, t.float()).double() - truth).abs()
        err_ref = (reference_optical_depth(f32, rays32, t.float()).double() - truth).abs()
    assert err_fast.max() <= F32_ERROR_RATIO * err_ref.max(), (err_fast.max(), err_ref.max())
    assert err_fast.mean() <= F32_ERROR_RATIO * err_ref.mean(), (err_fast.mean(), err_ref.mean())


@pytest.mark.parametrize(("mode", "n"), CASES)
def test_fast_optical_depth_gradients_equal_reference(mode, n):
    f = _field(mode, n)
    rays = _rays(12, seed=6, axis_aligned=2 if mode == "grid" else 0)
    t = 6.0 * torch.rand(12, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(7))
    t.requires_grad_()
    params = [p for p in (f.w, f.v, f.u) if isinstance(p, torch.nn.Parameter)]
    cot = torch.randn(12, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(8))
    g_fast = torch.autograd.grad((f.optical_depth(rays, t) * cot).sum(), [t, *params])
    g_ref = torch.autograd.grad((reference_optical_depth(f, rays, t) * cot).sum(), [t, *params])
    for gf, gr in zip(g_fast, g_ref, strict=True):
        torch.testing.assert_close(gf, gr, rtol=1e-8, atol=1e-9 * gr.abs().max().item())


def _with_params(f, names, values, fn):
    """Call ``fn()`` with ``f``'s parameters ``names`` replaced by the tensors ``values``."""
    saved = [(name, getattr(f, name)) for name in names]
    for name, new in zip(names, values, strict=True):
        delattr(f, name)
        setattr(f, name, new)
    try:
        return fn()
    finally:
        for name, p in saved:
            delattr(f, name)
            f.register_parameter(name, p)


@pytest.mark.parametrize("mode", ["gaussian", "grid"])
def test_fast_optical_depth_gradcheck_with_both_paths(mode):
    f = _field(mode, 5, w_scale=1.0)
    # One ray axis-aligned (exact zero slopes for the grid), one shallow pair for Gaussian.
    rays = _rays(4, seed=9, axis_aligned=1)
    names = [n for n in ("w", "v", "u") if isinstance(getattr(f, n), torch.nn.Parameter)]
    t = (1.0 + 4 * torch.rand(4, 3, dtype=torch.float64)).requires_grad_()
    along = f.optical_depth_along(rays)
    assert along.small_ray.numel() > 0 and bool((along.C != 0).any())

    def fn(t, *ps):
        return _with_params(f, names, ps, lambda: f.optical_depth_along(rays)(t))

    inputs = (t, *(getattr(f, n).detach().clone().requires_grad_() for n in names))
    assert torch.autograd.gradcheck(fn, inputs)


@pytest.mark.parametrize(("mode", "n"), CASES)
def test_fast_inverse_equals_bisection_on_the_reference(mode, n):
    f = _field(mode, n)
    m = 30
    rays = _rays(m, seed=10)
    near = torch.full((m,), 2.0, dtype=torch.float64)
    far = torch.full((m,), 6.0, dtype=torch.float64)
    lam = reference_optical_depth(f, rays, torch.stack([near, far], -1)).detach()
    frac = torch.rand(m, 12, dtype=torch.float64, generator=torch.Generator().manual_seed(11))
    tau = frac * (lam[:, 1:] - lam[:, :1])
    t_fast = f.invert_optical_depth(rays, tau, near, far)
    with torch.no_grad():
        t_ref, _ = invert_bisection(
            lambda t: reference_optical_depth(f, rays, t) - lam[:, :1],
            tau,
            near,
            far,
            tol=BISECTION_TOL_T,
        )
        resid = (reference_optical_depth(f, rays, t_fast) - lam[:, :1] - tau).abs()
        sigma = f.density(rays.at(t_fast))
    assert resid.max().item() <= 2 * INVERT_TAU_TOL
    # Same root: they differ by at most the tolerance band's width in t (τ error / σ).
    band = 2 * INVERT_TAU_TOL / sigma.clamp_min(1e-3) + BISECTION_TOL_T
    assert bool(((t_fast - t_ref).abs() <= band).all())
