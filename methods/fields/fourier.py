"""Fourier features with a square activation: a density whose optical depth is closed form.

σ(x) = (Σ_i w_i cos(u_i · x̂ + v_i))², x̂ = 2 · normalize(x) - 1 ∈ [-1, 1]^3 of the box
(the seed's "linear layer + square activation"). Along a ray r(t) = o + t d the phases are
affine, u_i · x̂ + v_i = a_i t + b_i, so

    σ(t) = ½ Σ_ij w_i w_j [cos((a_i - a_j) t + b_i - b_j) + cos((a_i + a_j) t + b_i + b_j)]

and every term integrates in closed form (O(N²) cosines per point):

    ∫_0^t cos(a s + b) ds = t · cos(a t / 2 + b) · sinc(a t / 2),   sinc(y) = sin(y) / y,

which is continuous through a = 0 (where it is t · cos(b)); :func:`sinc` switches to its Taylor
series near 0 so values and gradients stay accurate there. Using the symmetry of the double
sum, the diagonal difference terms are exactly t and the off-diagonal pairs are counted once:

    Λ(t) = ½ Σ_i w_i² t + ½ Σ_i w_i² F(2a_i, 2b_i) + Σ_{i<j} w_i w_j [F(a_i - a_j, b_i - b_j)
           + F(a_i + a_j, b_i + b_j)].

Evaluation (:class:`FourierOpticalDepth`): for a term with slope c ≠ 0 the integral is
(sin(c t + b) - sin b) / c, and with θ_i = a_i t + b_i the numerators are sin(θ_i ∓ θ_j) =
s_i c_j ∓ c_i s_j (s = sin θ, c = cos θ). So all those terms together are one bilinear form

    Σ_ij s_i(t) C_ij c_j(t) - Σ_ij s_i(0) C_ij c_j(0),
    C_ij = w_i w_j (1 / (a_i - a_j) + 1 / (a_i + a_j)),

per ray: N sines and cosines per point and a ``[N, N]`` matrix product, instead of N² cosines
and sincs. The quotient form loses accuracy as 1/|c| when a slope is near 0, so terms with
|c| · (box diagonal) < PAIR_SLOPE_MIN_PER_BOX leave C and are summed in the sinc form above
(per ray, only those). C and the list of those terms depend only on the ray, so they are built
once per batch of rays and serve every Λ query and Newton step of the inversion; the Newton
step's σ = (Σ_i w_i c_i)² reuses the same cosines.

Colour is not closed form (it need not be): a small MLP on the positional encoding of x̂ and
the encoded view direction.
"""

from __future__ import annotations

import itertools
import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from nvsbench.methods.encodings.positional import PositionalEncoding
from nvsbench.methods.fields.base import Field, RayOpticalDepth, flat_points
from nvsbench.methods.networks import MLPTrunk
from nvsbench.methods.numerics.newton import safeguarded_newton
from nvsbench.methods.rays import Rays

# Below this |y| the derivative of sin(y)/y is taken from its Taylor series (truncation error
# below float64 rounding there); above it the quotient (cos y - sinc y) / y loses at most
# ~eps / y² ≤ 100 eps of relative accuracy. The value itself is torch.sinc (exact at 0).
SINC_TAYLOR_BELOW = 0.1
# cos(π k · x̂) over x̂ ∈ [-1, 1]: the grid's fundamental has period 2, the normalised box.
GRID_FUNDAMENTAL = math.pi
# invert_optical_depth: safeguarded Newton (Λ' = σ is exact and O(N), Λ itself O(N²)). It stops
# once every |Λ(t) - τ| is below INVERT_TAU_TOL — an error of that size in τ moves the opacity
# y = 1 - e^{-τ} by less than it — or after INVERT_MAX_ITERS steps (Newton converges
# quadratically near the root; where it would leave the bracket a bisection step is taken).
INVERT_TAU_TOL = 1e-6
INVERT_MAX_ITERS = 16
INVERT_NOISE_ULPS = 16  # rounding floor of Λ, in units of eps · (scale of its terms)
FREQUENCY_MODES = ("grid", "gaussian")
# A term of Λ with slope c joins the bilinear form only when |c| · (box diagonal) is at least
# this (radians over the box): its quotient form's rounding error, ~eps · |phase| / |c|, is then
# no larger than the sinc form's, ~eps · |phase| · t, for rays of about a box diagonal or
# longer (the scenes' cameras sit ~2 diagonals out). The rest (~5 % of the terms for the
# Gaussian frequencies of fourier15 / fourier_square on lego_truck) use the sinc form.
PAIR_SLOPE_MIN_PER_BOX = 1.0


class _Sinc(torch.autograd.Function):
    """sin(y)/y: one fused kernel forward; the derivative (cos y - sinc y) / y, by its Taylor
    series -y/3 + y³/30 - y⁵/840 + y⁷/45360 below SINC_TAYLOR_BELOW (the quotient cancels
    catastrophically near 0; the series' truncation error y⁹/3991680 is < 3e-16 · |y| there)."""

    @staticmethod
    def forward(ctx, y):
        out = torch.sinc(y * (1.0 / math.pi))
        ctx.save_for_backward(y, out)
        return out

    @staticmethod
    def backward(ctx, g):
        y, out = ctx.saved_tensors
        small = y.abs() < SINC_TAYLOR_BELOW
        y_safe = torch.where(small, torch.ones_like(y), y)
        y2 = y * y
        series = -y / 3.0 * (1.0 - y2 / 10.0 * (1.0 - y2 / 28.0 * (1.0 - y2 / 54.0)))
        return g * torch.where(small, series, (torch.cos(y_safe) - out) / y_safe)


def sinc(y: Tensor) -> Tensor:
    """sin(y) / y (unnormalised), exact at 0, with accurate derivatives near 0."""
    return _Sinc.apply(y)


def integral_cos(a: Tensor, b: Tensor, t: Tensor) -> Tensor:
    """∫_0^t cos(a s + b) ds = t cos(a t / 2 + b) sinc(a t / 2) (broadcasting)."""
    half = 0.5 * a * t
    return t * torch.cos(half + b) * sinc(half)


def half_space_grid(k_max: int) -> Tensor:
    """Integer vectors in {-k_max..k_max}^3 with the first non-zero coordinate positive, plus 0.

    cos(-u·x + v) = cos(u·x - v): one of ±k suffices when the phase is free. Returns
    ``[((2 k_max + 1)^3 + 1) / 2, 3]``, the zero vector first.
    """
    if k_max < 0:
        raise ValueError(f"half_space_grid: k_max must be >= 0, got {k_max}")
    ks = [(0, 0, 0)]
    for k in itertools.product(range(-k_max, k_max + 1), repeat=3):
        nz = [c for c in k if c != 0]
        if nz and nz[0] > 0:
            ks.append(k)
    return torch.tensor(ks, dtype=torch.float32)


class FourierSquare(Field):
    """σ(x) = (Σ_i w_i cos(u_i · x̂ + v_i))² with a closed-form :meth:`optical_depth`.

    Args:
        aabb: ``[2, 3]`` scene box.
        n_features: N for ``frequencies="gaussian"`` (ignored for ``"grid"``).
        frequencies: ``"grid"`` — u = π k on the half-space integer grid |k|_∞ ≤ ``grid_max``
            (fixed); ``"gaussian"`` — u ~ N(0, ``freq_std``² I) (``learn_frequencies``).
        freq_std: standard deviation of the Gaussian frequencies (x̂ units, box = [-1, 1]).
        learn_frequencies: train u (Gaussian mode only; the grid is always fixed).
        weight_init_std: std of the initial w (default 1/√N: σ ≈ χ²₁ at init, mean 1).
        density_lr_mult: learning-rate multiplier of w, v, u relative to the colour MLP.
        color_pos_frequencies, color_layers, color_width, dir_frequencies: the colour MLP.
        seed: seeds the random frequencies and phases (the harness's cell seed by default 0).
    """

    def __init__(
        self,
        aabb=None,
        *,
        n_features: int = 32,
        frequencies: str = "gaussian",
        grid_max: int = 2,
        freq_std: float = 4.0,
        learn_frequencies: bool = True,
        weight_init_std: float | None = None,
        density_lr_mult: float = 10.0,
        color_pos_frequencies: int = 6,
        color_layers: int = 2,
        color_width: int = 64,
        dir_frequencies: int = 4,
        seed: int = 0,
    ):
        super().__init__(aabb)
        if frequencies not in FREQUENCY_MODES:
            raise ValueError(f"frequencies must be one of {FREQUENCY_MODES}, got {frequencies!r}")
        gen = torch.Generator().manual_seed(seed)
        if frequencies == "grid":
            u = GRID_FUNDAMENTAL * half_space_grid(grid_max)
            self.register_buffer("u", u)
        else:
            if n_features < 1:
                raise ValueError(f"n_features must be >= 1, got {n_features}")
            u = freq_std * torch.randn(n_features, 3, generator=gen)
            if learn_frequencies:
                self.u = nn.Parameter(u)
            else:
                self.register_buffer("u", u)
        n = self.u.shape[0]
        self.n_features = n
        self.frequencies = frequencies
        std = 1.0 / math.sqrt(n) if weight_init_std is None else weight_init_std
        self.w = nn.Parameter(std * torch.randn(n, generator=gen))
        self.v = nn.Parameter(2 * math.pi * torch.rand(n, generator=gen))
        self.density_lr_mult = density_lr_mult
        self.pos_enc = PositionalEncoding(3, color_pos_frequencies, True)
        self.dir_enc = PositionalEncoding(3, dir_frequencies, True)
        self.color_trunk = MLPTrunk(self.pos_enc.out_dim, color_layers, color_width)
        self.color_hidden = nn.Linear(color_width + self.dir_enc.out_dim, color_width)
        self.color_out = nn.Linear(color_width, 3)
        iu, ju = torch.triu_indices(n, n, offset=1)
        self.register_buffer("_pair_i", iu, persistent=False)
        self.register_buffer("_pair_j", ju, persistent=False)

    # -- density ---------------------------------------------------------------------------
    def _xhat(self, x: Tensor) -> Tensor:
        return 2.0 * self.normalize(x) - 1.0

    def density(self, x: Tensor) -> Tensor:
        """``x`` ``[..., 3]`` -> σ ``[...]``."""
        shape = x.shape[:-1]
        xh = self._xhat(flat_points(x, "FourierSquare.density: x"))
        f = torch.cos(torch.addmm(self.v, xh, self.u.T)) @ self.w
        return (f * f).reshape(shape)

    def forward(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        """``x``, ``d`` ``[..., 3]`` -> (σ ``[...]``, rgb ``[..., 3]``)."""
        if d.shape != x.shape:
            raise ValueError(f"FourierSquare: d {tuple(d.shape)} must match x {tuple(x.shape)}")
        shape = x.shape[:-1]
        xh = self._xhat(flat_points(x, "FourierSquare: x"))
        f = torch.cos(torch.addmm(self.v, xh, self.u.T)) @ self.w
        h = self.color_trunk(self.pos_enc(xh))
        hidden = F.linear(
            torch.cat([h, self.dir_enc(d.reshape(-1, 3))], -1),
            self.color_hidden.weight,
            self.color_hidden.bias,
        )
        rgb = torch.sigmoid(self.color_out(F.relu(hidden, inplace=True)))
        return (f * f).reshape(shape), rgb.reshape(*shape, 3)

    # -- closed-form optical depth ---------------------------------------------------------
    def ray_phases(self, rays: Rays) -> tuple[Tensor, Tensor]:
        """Per-ray slopes and offsets of the phases, u_i·x̂(o + t d) + v_i = a_i t + b_i.

        Returns ``(a, b)``, each ``[n_rays, N]``.
        """
        scale = 2.0 / (self.aabb[1] - self.aabb[0])  # x̂ = scale ⊙ x + shift
        shift = -scale * self.aabb[0] - 1.0
        a = (rays.directions * scale) @ self.u.T
        b = torch.addmm(self.v, rays.origins * scale + shift, self.u.T)
        return a, b

    def optical_depth_along(self, rays: Rays) -> FourierOpticalDepth:
        """Exact Λ along ``rays``: the per-ray bilinear form built once for several queries
        and inversions (differentiable in w, v, u); the
        :class:`~methods.fields.base.ExactOpticalDepth` capability."""
        return FourierOpticalDepth(self, rays)

    def optical_depth(self, rays: Rays, t: Tensor) -> Tensor:
        """Exact Λ(t) = ∫_0^t σ(o + s d) ds.

        Args:
            rays: ``n_rays`` rays (unit directions).
            t: ``[n_rays, n]`` ray parameters (≥ 0 for a monotone Λ).

        Returns:
            ``[n_rays, n]``. Cost: ``n_rays · n · N`` sines and cosines, an ``[N, N]`` matrix
            product per ray and point, and the sinc form of the few near-zero-slope terms.
        """
        return self.optical_depth_along(rays)(t)

    @torch.no_grad()
    def invert_optical_depth(self, rays: Rays, tau: Tensor, near: Tensor, far: Tensor) -> Tensor:
        """t ``[n_rays, m]`` in [near, far] with Λ(t) - Λ(near) = τ (no gradient); see
        :meth:`FourierOpticalDepth.invert`."""
        return self.optical_depth_along(rays).invert(tau, near, far)

    # -- training hooks --------------------------------------------------------------------
    def param_groups(self, lr: float) -> list[dict]:
        dens = [p for p in (self.w, self.v, self.u) if isinstance(p, nn.Parameter)]
        ids = {id(p) for p in dens}
        rest = [p for p in self.parameters() if id(p) not in ids and p.requires_grad]
        return [
            {"params": dens, "lr": lr * self.density_lr_mult},
            {"params": rest, "lr": lr},
        ]


class FourierOpticalDepth(RayOpticalDepth):
    """Λ of a :class:`FourierSquare` along fixed rays (see the module docstring).

    Built once per batch of rays: the phases' slopes and offsets ``a, b`` ``[n_rays, N]``, the
    bilinear matrices ``C`` ``[n_rays, N, N]`` and their value at t = 0, and the list of
    near-zero-slope terms (ray index, slope, offset, coefficient) summed in the sinc form.
    Differentiable in the field's parameters through all of them.
    """

    def __init__(self, field: FourierSquare, rays: Rays):
        super().__init__(rays)
        a, b = field.ray_phases(rays)  # [n_rays, N]
        w = field.w.to(a.dtype)
        self.a, self.b, self.w = a, b, w
        self.w2 = (w * w).sum()
        diag = (field.aabb[1] - field.aabb[0]).norm().to(a.dtype)
        slope_min = PAIR_SLOPE_MIN_PER_BOX / diag
        # Full-matrix form of the pair sum: entry (i, j) carries 1/(a_i - a_j) and
        # 1/(a_i + a_j); i = j of the difference is the linear term ½ Σ w² t (slope 0).
        diff = a[:, :, None] - a[:, None, :]  # [n_rays, N, N]
        summ = a[:, :, None] + a[:, None, :]
        big_d = diff.abs() >= slope_min
        big_s = summ.abs() >= slope_min
        one = torch.ones_like(diff)
        inv = torch.where(big_d, 1.0 / torch.where(big_d, diff, one), 0.0) + torch.where(
            big_s, 1.0 / torch.where(big_s, summ, one), 0.0
        )
        self.C = (w[:, None] * w[None, :]) * inv  # [n_rays, N, N]
        self.C_abs_sum = self.C.detach().abs().sum((-2, -1))  # [n_rays]: scale of its rounding
        self.bilinear_0 = self._bilinear(torch.sin(b)[:, None, :], torch.cos(b)[:, None, :])[:, 0]
        # The terms left out of C, in the sinc form: q runs over the N diagonal sums (slope
        # 2 a_i), then the i < j differences and sums, as the triangle of the pair sum.
        i, j = field._pair_i, field._pair_j
        slope = torch.cat([2 * a, a[:, i] - a[:, j], a[:, i] + a[:, j]], dim=-1)  # [n_rays, Q]
        offset = torch.cat([2 * b, b[:, i] - b[:, j], b[:, i] + b[:, j]], dim=-1)
        wij = w[i] * w[j]
        coef = torch.cat([0.5 * w * w, wij, wij])  # [Q]
        ray, q = (slope.detach().abs() < slope_min).nonzero(as_tuple=True)
        self.small_ray = ray  # [n_small]
        self.small_slope = slope[ray, q]
        self.small_offset = offset[ray, q]
        self.small_coef = coef[q]

    def _bilinear(self, s: Tensor, c: Tensor) -> Tensor:
        """Σ_ij s_i C_ij c_j for ``s, c`` ``[n_rays, n, N]`` → ``[n_rays, n]``."""
        return (torch.bmm(s, self.C) * c).sum(-1)

    def _lam_cos(self, t: Tensor) -> tuple[Tensor, Tensor]:
        """(Λ(t) ``[n_rays, n]``, cos θ(t) ``[n_rays, n, N]``)."""
        if t.ndim != 2 or t.shape[0] != len(self.rays):
            raise ValueError(
                f"FourierSquare.optical_depth: t must be [n_rays={len(self.rays)}, n], "
                f"got {tuple(t.shape)}"
            )
        theta = torch.addcmul(self.b[:, None, :], self.a[:, None, :], t[..., None])
        cos = torch.cos(theta)
        lam = 0.5 * self.w2 * t + self._bilinear(torch.sin(theta), cos) - self.bilinear_0[:, None]
        if self.small_ray.numel():
            terms = integral_cos(
                self.small_slope[:, None], self.small_offset[:, None], t[self.small_ray]
            )  # [n_small, n]
            lam = lam.index_add(0, self.small_ray, terms * self.small_coef[:, None])
        return lam, cos

    def __call__(self, t: Tensor) -> Tensor:
        """Λ(t) = ∫_0^t σ from each ray's origin, ``t`` ``[n_rays, n]`` → ``[n_rays, n]``."""
        return self._lam_cos(t)[0]

    @torch.no_grad()
    def invert(self, tau: Tensor, near: Tensor, far: Tensor) -> Tensor:
        """t ``[n_rays, m]`` in [near, far] with Λ(t) - Λ(near) = τ (no gradient).

        Args:
            tau: ``[n_rays, m]`` targets in [0, Λ(far) - Λ(near)].
            near, far: ``[n_rays]`` bracket.

        Safeguarded Newton (:func:`~methods.numerics.newton.safeguarded_newton`, with rtsafe's
        step halving) on the exact Λ with the exact derivative σ = (Σ w_i cos θ_i)², all
        targets of a ray at once; it stops when every residual is below INVERT_TAU_TOL (or
        Λ's rounding floor) or after INVERT_MAX_ITERS steps. Targets beyond the bracket's
        optical depth return ``far``.
        """
        n_rays = len(self.rays)
        if (
            tau.ndim != 2
            or tau.shape[0] != n_rays
            or near.shape != (n_rays,)
            or far.shape != near.shape
        ):
            raise ValueError(
                f"invert_optical_depth: tau must be [n_rays={n_rays}, m] and near/far "
                f"[n_rays]; got {tuple(tau.shape)}, {tuple(near.shape)}, {tuple(far.shape)}"
            )
        ends = self(torch.stack([near, far], dim=-1))
        lam_near = ends[:, :1]
        a = near[:, None].expand_as(tau).clone()
        b = far[:, None].expand_as(tau).clone()
        lam_a = torch.zeros_like(tau)
        lam_b = (ends[:, 1:] - lam_near).expand_as(tau).clone()
        tiny = torch.finfo(tau.dtype).tiny
        denom = (lam_b - lam_a).clamp_min(tiny)
        t = a + (b - a) * ((tau - lam_a) / denom).clamp(0.0, 1.0)  # secant start
        # Λ's rounding error grows with the magnitude of its terms — Σ_q |coef_q| t ≤ 2 Σ w² t
        # for the sinc-form terms, Σ |C_ij| for the bilinear form (|sin|, |cos| ≤ 1; measured
        # in float32 ~5 ulps of it on fourier15 / fourier_square): below that floor the
        # residual is noise, and chasing it would only bisect away.
        scale = 2 * self.w2 * b + self.C_abs_sum[:, None]
        tol = INVERT_TAU_TOL + INVERT_NOISE_ULPS * torch.finfo(tau.dtype).eps * scale
        w = self.w

        def residual(t):
            lam, cos = self._lam_cos(t)
            return lam - lam_near - tau, (cos @ w) ** 2

        return safeguarded_newton(residual, t, a, b, tol, max_iters=INVERT_MAX_ITERS, halve=True)


__all__ = [
    "FourierOpticalDepth",
    "FourierSquare",
    "PAIR_SLOPE_MIN_PER_BOX",
    "GRID_FUNDAMENTAL",
    "INVERT_MAX_ITERS",
    "INVERT_TAU_TOL",
    "SINC_TAYLOR_BELOW",
    "half_space_grid",
    "integral_cos",
    "sinc",
]
