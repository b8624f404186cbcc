"""Encodings: real spherical harmonics and the positional encoding."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.special import lpmv

from nvsbench.methods.encodings import sh
from nvsbench.methods.encodings.sh import SHEncoding, eval_sh, sh_basis, sh_dim

# Gauss–Legendre in cos θ times a uniform φ grid integrates polynomials of degree ≤ 2·N_GL - 1
# in z and trigonometric polynomials of order < N_PHI in φ exactly: products of two degree-3
# harmonics (degree 6) are integrated to rounding error.
N_GL, N_PHI = 16, 16
ORTHO_TOL_QUAD = 1e-12  # exact quadrature in float64: only rounding remains
N_MC = 200_000  # Monte-Carlo points for the second, independent orthonormality check
# The standard error of each Gram entry 4π·mean(Y_i Y_j) is ≤ 0.0031 at N_MC (measured), so
# 0.02 is > 6σ for any of the 256 entries.
ORTHO_TOL_MC = 0.02
CLOSED_FORM_TOL = 1e-12


def _sphere_quadrature(dtype=torch.float64):
    ct, w = np.polynomial.legendre.leggauss(N_GL)
    ct, w = torch.tensor(ct, dtype=dtype), torch.tensor(w, dtype=dtype)
    phi = torch.arange(N_PHI, dtype=dtype) * (2 * math.pi / N_PHI)
    st = (1 - ct**2).sqrt()
    d = torch.stack(
        [st[:, None] * phi.cos(), st[:, None] * phi.sin(), ct[:, None].expand(N_GL, N_PHI)], -1
    )
    weights = (w[:, None] * (2 * math.pi / N_PHI)).expand(N_GL, N_PHI)
    return d.reshape(-1, 3), weights.reshape(-1)


def _real_sh_reference(d: np.ndarray, lmax: int) -> np.ndarray:
    """Real SH from associated Legendre functions (scipy, Condon–Shortley phase included)."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    theta, phi = np.arccos(np.clip(z, -1, 1)), np.arctan2(y, x)
    cols = []
    for l in range(lmax + 1):
        for m in range(-l, l + 1):
            am = abs(m)
            n = math.sqrt(
                (2 * l + 1) / (4 * math.pi) * math.factorial(l - am) / math.factorial(l + am)
            )
            p = lpmv(am, l, np.cos(theta))
            if m == 0:
                cols.append(n * p)
            elif m > 0:
                cols.append(math.sqrt(2) * n * p * np.cos(am * phi))
            else:
                cols.append(math.sqrt(2) * n * p * np.sin(am * phi))
    return np.stack(cols, -1)


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_sh_orthonormal_quadrature(degree):
    d, w = _sphere_quadrature()
    y = sh_basis(d, degree)
    assert y.shape == (d.shape[0], (degree + 1) ** 2) == (d.shape[0], sh_dim(degree))
    gram = torch.einsum("n,ni,nj->ij", w, y, y)
    eye = torch.eye(y.shape[-1], dtype=gram.dtype)
    assert (gram - eye).abs().max().item() < ORTHO_TOL_QUAD


def test_sh_orthonormal_monte_carlo():
    g = torch.Generator().manual_seed(0)
    d = torch.randn(N_MC, 3, generator=g, dtype=torch.float64)
    d = d / d.norm(dim=-1, keepdim=True)
    y = sh_basis(d, 3)
    gram = 4 * math.pi * (y.T @ y) / N_MC
    assert (gram - torch.eye(16, dtype=gram.dtype)).abs().max().item() < ORTHO_TOL_MC


def test_sh_matches_associated_legendre_closed_form():
    g = torch.Generator().manual_seed(1)
    d = torch.randn(500, 3, generator=g, dtype=torch.float64)
    d = d / d.norm(dim=-1, keepdim=True)
    ref = _real_sh_reference(d.numpy(), 3)
    got = sh_basis(d, 3).numpy()
    np.testing.assert_allclose(got, ref, atol=CLOSED_FORM_TOL, rtol=0)


def test_sh_named_constants_and_known_values():
    assert sh.C0 == pytest.approx(0.28209479177387814, abs=1e-15)
    assert sh.C1 == pytest.approx(0.4886025119029199, abs=1e-15)
    assert sh.C2_XY == pytest.approx(1.0925484305920792, abs=1e-15)
    assert sh.C2_Z == pytest.approx(0.31539156525252005, abs=1e-15)
    assert sh.C2_XX_YY == pytest.approx(0.5462742152960396, abs=1e-15)
    assert sh.C3_3 == pytest.approx(0.5900435899266435, abs=1e-15)
    assert sh.C3_2 == pytest.approx(2.890611442640554, abs=1e-15)
    assert sh.C3_1 == pytest.approx(0.4570457994644658, abs=1e-15)
    assert sh.C3_0 == pytest.approx(0.3731763325901154, abs=1e-15)
    assert sh.C3_2H == pytest.approx(1.445305721320277, abs=1e-15)
    # +z: only m = 0 terms survive; Y_l^0(+z) = sqrt((2l+1)/4π).
    y = sh_basis(torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), 3)
    expect = torch.zeros(16, dtype=torch.float64)
    for l in range(4):
        expect[l * l + l] = math.sqrt((2 * l + 1) / (4 * math.pi))
    torch.testing.assert_close(y, expect, atol=1e-14, rtol=0)
    # +x: Y_1^1 = -C1 (Condon–Shortley phase, as svox2 / tiny-cuda-nn).
    y = sh_basis(torch.tensor([1.0, 0.0, 0.0]), 1)
    torch.testing.assert_close(y, torch.tensor([sh.C0, 0.0, 0.0, -sh.C1]))


def test_sh_lower_degree_is_prefix_and_batch_shapes():
    d = torch.nn.functional.normalize(torch.randn(2, 5, 7, 3), dim=-1)
    full = sh_basis(d, 3)
    assert full.shape == (2, 5, 7, 16)
    for k in range(3):
        torch.testing.assert_close(sh_basis(d, k), full[..., : (k + 1) ** 2])
    enc = SHEncoding(2)
    assert enc.out_dim == 9 and enc(d).shape == (2, 5, 7, 9)


def test_sh_eval_and_errors():
    d = torch.nn.functional.normalize(torch.randn(10, 3), dim=-1)
    b = sh_basis(d, 2)
    c = torch.randn(10, 3, 9)
    torch.testing.assert_close(eval_sh(c, b), torch.einsum("nck,nk->nc", c, b))
    with pytest.raises(ValueError, match="degree"):
        sh_basis(d, 4)
    with pytest.raises(ValueError, match="directions"):
        sh_basis(torch.zeros(4, 2), 1)
    with pytest.raises(ValueError, match="basis"):
        eval_sh(torch.zeros(10, 3, 4), b)


# -- positional encoding -------------------------------------------------------------------
PE_TOL = 1e-5  # cos(y) evaluated as sin(y + π/2): float32 rounding of y + π/2 at |y| ≲ 2^9


@pytest.mark.parametrize("include_input", [True, False])
@pytest.mark.parametrize("n_freq", [1, 4, 10])
def test_positional_matches_reference_and_dims(include_input, n_freq):
    from nvsbench.methods.encodings.positional import (
        PositionalEncoding,
        positional_encoding_reference,
    )

    enc = PositionalEncoding(3, n_freq, include_input)
    x = torch.rand(4, 6, 3) * 2 - 1
    y = enc(x)
    assert enc.out_dim == 3 * (2 * n_freq + int(include_input)) == y.shape[-1]
    assert y.shape[:-1] == (4, 6)
    torch.testing.assert_close(
        y, positional_encoding_reference(x, n_freq, include_input), atol=PE_TOL, rtol=0
    )
    x64 = x.double()
    torch.testing.assert_close(
        enc(x64), positional_encoding_reference(x64, n_freq, include_input), atol=1e-12, rtol=0
    )


def test_positional_closed_form_values_and_gradient():
    from nvsbench.methods.encodings.positional import PositionalEncoding

    enc = PositionalEncoding(1, 3, include_input=True)
    x = torch.tensor([[0.3]], dtype=torch.float64)
    expect = (
        [0.3] + [math.sin(2**k * 0.3) for k in range(3)] + [math.cos(2**k * 0.3) for k in range(3)]
    )
    torch.testing.assert_close(enc(x)[0], torch.tensor(expect, dtype=torch.float64))
    xg = torch.rand(5, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(PositionalEncoding(3, 4), (xg,))


def test_positional_errors():
    from nvsbench.methods.encodings.positional import PositionalEncoding

    with pytest.raises(ValueError, match=r"\[\.\.\., 3\]"):
        PositionalEncoding(3, 2)(torch.zeros(5, 2))
    with pytest.raises(ValueError, match="empty"):
        PositionalEncoding(3, 0, include_input=False)
    assert PositionalEncoding(3, 0).out_dim == 3
