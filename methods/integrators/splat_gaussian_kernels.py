"""Compiled covariance and SH colour of 3D Gaussians, for the ``splat`` integrator's ``numba``
backend (:mod:`methods.integrators.splat_numba`): the maths of the ``gaussians`` field's
``covariances()`` and ``colors()`` (``methods/fields/gaussians.py``) from its raw parameters,
forward and backward by hand, so a render's whole step is compiled.

* ``Σ = R S Sᵀ Rᵀ``: ``R`` from the normalised quaternion ``(w, x, y, z)``, ``S = diag(exp
  log_scales)``.
* colour ``= clamp(Σ_k c_k Y_k(d) + 0.5, 0, 1)``, ``d`` the unit direction from the camera
  centre to the mean (its norm clamped at 1e-12), ``Y_k`` the real SH basis of
  ``methods/encodings/sh.py`` up to the active degree; the clamp passes gradient inside
  ``[0, 1]`` (its ends included), as torch's does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from nvsbench.methods.encodings.sh import (
    C0,
    C1,
    C2_XX_YY,
    C2_XY,
    C2_Z,
    C3_0,
    C3_1,
    C3_2,
    C3_2H,
    C3_3,
)

JIT = {"cache": True, "fastmath": False}
ZERO, HALF, ONE, TWO, THREE, FOUR, SIX, EIGHT = (np.float32(v) for v in (0, 0.5, 1, 2, 3, 4, 6, 8))
NORM_MIN = np.float32(1e-12)
K = (
    np.float32(C0),
    np.float32(C1),
    np.float32(C2_XY),
    np.float32(C2_Z),
    np.float32(C2_XX_YY),
    np.float32(C3_3),
    np.float32(C3_2),
    np.float32(C3_1),
    np.float32(C3_0),
    np.float32(C3_2H),
)


@njit(**JIT)
def _rotation(q, i):
    """``(w, x, y, z, |q|, R [3, 3])`` of quaternion row ``i`` (normalised)."""
    nrm = math.sqrt(q[i, 0] * q[i, 0] + q[i, 1] * q[i, 1] + q[i, 2] * q[i, 2] + q[i, 3] * q[i, 3])
    w, x, y, z = q[i, 0] / nrm, q[i, 1] / nrm, q[i, 2] / nrm, q[i, 3] / nrm
    r = np.empty((3, 3), q.dtype)
    r[0, 0] = ONE - TWO * (y * y + z * z)
    r[0, 1] = TWO * (x * y - w * z)
    r[0, 2] = TWO * (x * z + w * y)
    r[1, 0] = TWO * (x * y + w * z)
    r[1, 1] = ONE - TWO * (x * x + z * z)
    r[1, 2] = TWO * (y * z - w * x)
    r[2, 0] = TWO * (x * z - w * y)
    r[2, 1] = TWO * (y * z + w * x)
    r[2, 2] = ONE - TWO * (x * x + y * y)
    return w, x, y, z, nrm, r


@njit(**JIT)
def _basis(x, y, z, degree, out):
    """The real SH basis at unit ``(x, y, z)`` into ``out[:(degree + 1)²]``."""
    out[0] = K[0]
    if degree >= 1:
        out[1], out[2], out[3] = -K[1] * y, K[1] * z, -K[1] * x
    if degree >= 2:
        xx, yy, zz = x * x, y * y, z * z
        out[4] = K[2] * (x * y)
        out[5] = -K[2] * (y * z)
        out[6] = K[3] * (TWO * zz - xx - yy)
        out[7] = -K[2] * (x * z)
        out[8] = K[4] * (xx - yy)
    if degree >= 3:
        f = FOUR * zz - xx - yy
        out[9] = -K[5] * y * (THREE * xx - yy)
        out[10] = K[6] * (x * y) * z
        out[11] = -K[7] * y * f
        out[12] = K[8] * z * (TWO * zz - THREE * xx - THREE * yy)
        out[13] = -K[7] * x * f
        out[14] = K[9] * z * (xx - yy)
        out[15] = -K[5] * x * (xx - THREE * yy)


@njit(**JIT)
def _basis_grad(x, y, z, degree, g):
    """``(d/dx, d/dy, d/dz)`` of ``Σ_k g[k] Y_k`` at ``(x, y, z)`` (each coordinate free)."""
    gx = gy = gz = ZERO
    if degree >= 1:
        gy -= K[1] * g[1]
        gz += K[1] * g[2]
        gx -= K[1] * g[3]
    if degree >= 2:
        gx += K[2] * (y * g[4] - z * g[7]) - TWO * K[3] * x * g[6] + TWO * K[4] * x * g[8]
        gy += K[2] * (x * g[4] - z * g[5]) - TWO * K[3] * y * g[6] - TWO * K[4] * y * g[8]
        gz += K[2] * (-y * g[5] - x * g[7]) + FOUR * K[3] * z * g[6]
    if degree >= 3:
        xx, yy, zz = x * x, y * y, z * z
        f = FOUR * zz - xx - yy
        gx += -K[5] * (SIX * x * y) * g[9] + K[6] * y * z * g[10] + K[7] * TWO * x * y * g[11]
        gx += -K[8] * SIX * x * z * g[12] - K[7] * (f - TWO * xx) * g[13]
        gx += K[9] * TWO * x * z * g[14] - K[5] * THREE * (xx - yy) * g[15]
        gy += -K[5] * THREE * (xx - yy) * g[9] + K[6] * x * z * g[10]
        gy += -K[7] * (f - TWO * yy) * g[11] - K[8] * SIX * y * z * g[12]
        gy += K[7] * TWO * x * y * g[13] - K[9] * TWO * y * z * g[14] + K[5] * SIX * x * y * g[15]
        gz += K[6] * x * y * g[10] - K[7] * EIGHT * y * z * g[11]
        gz += K[8] * (SIX * zz - THREE * xx - THREE * yy) * g[12] - K[7] * EIGHT * x * z * g[13]
        gz += K[9] * (xx - yy) * g[14]
    return gx, gy, gz


@njit(**JIT)
def _direction(means, i, center):
    dx, dy, dz = means[i, 0] - center[0], means[i, 1] - center[1], means[i, 2] - center[2]
    nrm = math.sqrt(dx * dx + dy * dy + dz * dz)
    s = max(nrm, NORM_MIN)
    return dx / s, dy / s, dz / s, nrm, s


@njit(parallel=True, **JIT)
def forward(means, log_scales, quats, dc, rest, degree, center):
    """``(covariances [n, 3, 3], colours [n, 3])``; ``dc [n, 3, 1]``, ``rest [n, 3, K - 1]``
    the SH coefficients (those beyond ``degree`` unread)."""
    n = means.shape[0]
    dt = means.dtype
    covs = np.empty((n, 3, 3), dt)
    colors = np.empty((n, 3), dt)
    for i in prange(n):
        _, _, _, _, _, r = _rotation(quats, i)
        e0, e1, e2 = (
            math.exp(log_scales[i, 0]),
            math.exp(log_scales[i, 1]),
            math.exp(log_scales[i, 2]),
        )
        for a in range(3):
            for b in range(3):
                covs[i, a, b] = (
                    r[a, 0] * e0 * (r[b, 0] * e0)
                    + r[a, 1] * e1 * (r[b, 1] * e1)
                    + r[a, 2] * e2 * (r[b, 2] * e2)
                )
        x, y, z, _, _ = _direction(means, i, center)
        basis = np.zeros(16, dt)
        _basis(x, y, z, degree, basis)
        nb = (degree + 1) * (degree + 1)
        for c in range(3):
            v = dc[i, c, 0] * basis[0]
            for k in range(1, nb):
                v += rest[i, c, k - 1] * basis[k]
            colors[i, c] = min(max(v + HALF, ZERO), ONE)
    return covs, colors


@njit(parallel=True, **JIT)
def backward(means, log_scales, quats, dc, rest, degree, center, g_cov, g_col):
    """``(d means [n, 3] (through the view direction), d log_scales, d quats, d dc, d rest)``
    from the gradients of the covariances (any, not only symmetric) and the colours."""
    n = means.shape[0]
    dt = means.dtype
    d_means = np.zeros((n, 3), dt)
    d_ls = np.empty((n, 3), dt)
    d_q = np.empty((n, 4), dt)
    d_dc = np.zeros(dc.shape, dt)
    d_rest = np.zeros(rest.shape, dt)
    for i in prange(n):
        w, x, y, z, qn, r = _rotation(quats, i)
        e = np.empty(3, dt)
        for j in range(3):
            e[j] = math.exp(log_scales[i, j])
        # Σ = M Mᵀ, M = R diag(e): dM = (G + Gᵀ) M
        dr = np.empty((3, 3), dt)
        for a in range(3):
            for j in range(3):
                acc = ZERO
                for b in range(3):
                    acc += (g_cov[i, a, b] + g_cov[i, b, a]) * (r[b, j] * e[j])
                dr[a, j] = acc * e[j]
        for j in range(3):
            acc = ZERO
            for a in range(3):
                acc += dr[a, j] * r[a, j]  # = dM[a, j] · R[a, j] · e_j: d log e_j
            d_ls[i, j] = acc
        gw = TWO * (-z * dr[0, 1] + y * dr[0, 2] + z * dr[1, 0] - x * dr[1, 2])
        gw += TWO * (-y * dr[2, 0] + x * dr[2, 1])
        gx = TWO * (y * dr[0, 1] + z * dr[0, 2] + y * dr[1, 0] - TWO * x * dr[1, 1])
        gx += TWO * (-w * dr[1, 2] + z * dr[2, 0] + w * dr[2, 1] - TWO * x * dr[2, 2])
        gy = TWO * (-TWO * y * dr[0, 0] + x * dr[0, 1] + w * dr[0, 2] + x * dr[1, 0])
        gy += TWO * (z * dr[1, 2] - w * dr[2, 0] + z * dr[2, 1] - TWO * y * dr[2, 2])
        gz = TWO * (-TWO * z * dr[0, 0] - w * dr[0, 1] + x * dr[0, 2] + w * dr[1, 0])
        gz += TWO * (-TWO * z * dr[1, 1] + y * dr[1, 2] + x * dr[2, 0] + y * dr[2, 1])
        dot = w * gw + x * gx + y * gy + z * gz
        d_q[i, 0] = (gw - w * dot) / qn
        d_q[i, 1] = (gx - x * dot) / qn
        d_q[i, 2] = (gy - y * dot) / qn
        d_q[i, 3] = (gz - z * dot) / qn
        # colour
        ux, uy, uz, nrm, s = _direction(means, i, center)
        basis = np.zeros(16, dt)
        _basis(ux, uy, uz, degree, basis)
        nb = (degree + 1) * (degree + 1)
        gb = np.zeros(16, dt)
        for c in range(3):
            v = dc[i, c, 0] * basis[0]
            for k in range(1, nb):
                v += rest[i, c, k - 1] * basis[k]
            v += HALF
            if v < ZERO or v > ONE:
                continue
            gc = g_col[i, c]
            d_dc[i, c, 0] = gc * basis[0]
            gb[0] += gc * dc[i, c, 0]
            for k in range(1, nb):
                d_rest[i, c, k - 1] = gc * basis[k]
                gb[k] += gc * rest[i, c, k - 1]
        gux, guy, guz = _basis_grad(ux, uy, uz, degree, gb)
        if nrm >= NORM_MIN:  # u = d / |d|: du → (du − u (u·du)) / |d|
            proj = ux * gux + uy * guy + uz * guz
            gux, guy, guz = gux - ux * proj, guy - uy * proj, guz - uz * proj
        d_means[i, 0], d_means[i, 1], d_means[i, 2] = gux / s, guy / s, guz / s
    return d_means, d_ls, d_q, d_dc, d_rest
