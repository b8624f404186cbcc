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
from nvsbench.methods.fields.base import ClosedFormRayOpticalDepth, Field, flat_points
from nvsbench.methods.networks import MLPTrunk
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
# optical_depth without autograd works on ray chunks of at most this many [ray, t, term]
# elements (4 MiB in float32, about one core's L2 here): memory-bound cosines stay in cache.
OPTICAL_DEPTH_CHUNK_ELEMENTS = 2**20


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

    def optical_depth(self, rays: Rays, t: Tensor) -> Tensor:
        """Exact Λ(t) = ∫_0^t σ(o + s d) ds.

        Args:
            rays: ``n_rays`` rays (unit directions).
            t: ``[n_rays, n]`` ray parameters (≥ 0 for a monotone Λ).

        Returns:
            ``[n_rays, n]``. Cost and memory: ``n_rays · n · N²`` cosines.
        """
        if t.ndim != 2 or t.shape[0] != len(rays):
            raise ValueError(
                f"FourierSquare.optical_depth: t must be [n_rays={len(rays)}, n], "
                f"got {tuple(t.shape)}"
            )
        a, b = self.ray_phases(rays)
        w = self.w.to(t.dtype)
        i, j = self._pair_i, self._pair_j
        # Terms q: N diagonal sums, then the i<j differences and sums. [n_rays, Q] each.
        slope = torch.cat([2 * a, a[:, i] - a[:, j], a[:, i] + a[:, j]], dim=-1)
        offset = torch.cat([2 * b, b[:, i] - b[:, j], b[:, i] + b[:, j]], dim=-1)
        wij = w[i] * w[j]
        coef = torch.cat([0.5 * w * w, wij, wij])  # [Q]
        linear = 0.5 * (w * w).sum() * t
        n_rays, n, q = t.shape[0], t.shape[1], coef.shape[0]
        if torch.is_grad_enabled() or n_rays * n * q <= OPTICAL_DEPTH_CHUNK_ELEMENTS:
            terms = integral_cos(slope[:, None, :], offset[:, None, :], t[..., None])
            return linear + terms @ coef  # terms: [n_rays, n, Q]
        # Without autograd (inversion, evaluation) rays go in chunks whose [rays, n, Q] terms
        # stay cache-sized: the same numbers, less memory traffic.
        step = max(1, OPTICAL_DEPTH_CHUNK_ELEMENTS // (n * q))
        out = torch.empty_like(t)
        for start in range(0, n_rays, step):
            sl = slice(start, start + step)
            terms = integral_cos(slope[sl, None, :], offset[sl, None, :], t[sl, :, None])
            out[sl] = linear[sl] + terms @ coef
        return out

    def optical_depth_along(self, rays: Rays) -> ClosedFormRayOpticalDepth:
        """Λ along ``rays`` (:meth:`optical_depth`), inverted by :meth:`invert_optical_depth`:
        the :class:`~methods.fields.base.ExactOpticalDepth` capability."""
        return ClosedFormRayOpticalDepth(self, rays)

    @torch.no_grad()
    def invert_optical_depth(self, rays: Rays, tau: Tensor, near: Tensor, far: Tensor) -> Tensor:
        """t ``[n_rays, m]`` in [near, far] with Λ(t) - Λ(near) = τ (no gradient).

        Args:
            rays: ``n_rays`` rays.
            tau: ``[n_rays, m]`` targets in [0, Λ(far) - Λ(near)].
            near, far: ``[n_rays]`` bracket.

        Safeguarded Newton on the exact Λ with the exact derivative σ; targets beyond the
        bracket's optical depth return ``far``.
        """
        if (
            tau.ndim != 2
            or tau.shape[0] != len(rays)
            or near.shape != (len(rays),)
            or far.shape != near.shape
        ):
            raise ValueError(
                f"invert_optical_depth: tau must be [n_rays={len(rays)}, m] and near/far "
                f"[n_rays]; got {tuple(tau.shape)}, {tuple(near.shape)}, {tuple(far.shape)}"
            )
        lam_near = self.optical_depth(rays, near[:, None])
        a = near[:, None].expand_as(tau).clone()
        b = far[:, None].expand_as(tau).clone()
        lam_a = torch.zeros_like(tau)
        lam_b = (self.optical_depth(rays, far[:, None]) - lam_near).expand_as(tau).clone()
        denom = (lam_b - lam_a).clamp_min(torch.finfo(tau.dtype).tiny)
        t = a + (b - a) * ((tau - lam_a) / denom).clamp(0.0, 1.0)  # secant start
        # Λ's rounding error grows with the magnitude of its terms, Σ_q |coef_q| t ≤ 2 Σ w² t:
        # below that floor the residual is noise, and chasing it would only bisect away.
        w2 = (self.w * self.w).sum()
        tol = INVERT_TAU_TOL + INVERT_NOISE_ULPS * torch.finfo(tau.dtype).eps * 2 * w2 * b
        step_old = b - a  # rtsafe (Numerical Recipes): bisect where Newton would leave the
        for _ in range(INVERT_MAX_ITERS):  # bracket or not halve its step
            lam = self.optical_depth(rays, t) - lam_near
            resid = lam - tau
            done = resid.abs() <= tol
            if bool(done.all()):
                break
            below = resid < 0
            a = torch.where(below, t, a)
            b = torch.where(below, b, t)
            sigma = self.density(rays.at(t))
            step = resid / sigma.clamp_min(torch.finfo(tau.dtype).tiny)
            newton = t - step
            take = (sigma > 0) & (newton > a) & (newton < b) & (2 * step.abs() <= step_old)
            t_new = torch.where(done, t, torch.where(take, newton, 0.5 * (a + b)))
            step_old = (t_new - t).abs()
            t = t_new
        return t

    # -- training hooks --------------------------------------------------------------------
    def param_groups(self, lr: float) -> list[dict]:
        dens = [p for p in (self.w, self.v, self.u) if isinstance(p, nn.Parameter)]
        ids = {id(p) for p in dens}
        rest = [p for p in self.parameters() if id(p) not in ids and p.requires_grad]
        return [
            {"params": dens, "lr": lr * self.density_lr_mult},
            {"params": rest, "lr": lr},
        ]


__all__ = [
    "FourierSquare",
    "GRID_FUNDAMENTAL",
    "INVERT_MAX_ITERS",
    "INVERT_TAU_TOL",
    "SINC_TAYLOR_BELOW",
    "half_space_grid",
    "integral_cos",
    "sinc",
]
