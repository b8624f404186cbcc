"""1D volumes along one ray: fog, wall and glass profiles with exact integrals (docs/design.md §5).

A profile is data (``configs/volume1d/<name>.yaml``): increasing knots ``t`` on
``[t_near, t_far] = [t[0], t[-1]]``, densities ``sigma`` (σ_k ≥ 0) and colours ``rgb`` per knot.
Density and colour are linearly interpolated between knots; σ = 0 outside the knots (so the
optical depth from the ray origin s = 0 equals the one from ``t[0]``), colour is held constant.

On a segment ``[t_a, t_b]`` of length h write s = t - t_a, σ(s) = σ_a + m·s, c(s) = c_a + g·s,
and the dimensionless a = σ_a·h, b = m·h²/2, so the segment's optical depth is ΔΛ = a + b.

Closed forms (all differentiable in torch, float64 is what the tests use):

* optical depth Λ(t) = Λ_a + σ_a·s + m·s²/2 (piecewise quadratic), opacity O = 1 - exp(-Λ);
* the rendered colour C = ∫ σ T c dt. Per segment, by parts,
  ``C_seg = T_a·[c_a·(1 - e^{-ΔΛ}) + (c_b - c_a)·G(a, b)]`` with
  ``G = F(a, b) - e^{-ΔΛ}`` and ``F(a, b) = ∫_0^1 exp(-a·u - b·u²) du``. F is closed form:
  b > 0: erfcx (scaled complementary error function); b < 0: Dawson's integral; |b| ≤
  ``SLOPE_SERIES_MAX``: a 5-term Taylor series in b whose coefficients J_n(a) = ∫_0^1 uⁿ e^{-au} du
  are a power series (a ≤ ``J_SERIES_MAX``) or the stable upward recursion (larger a). The
  erfcx / Dawson forms divide a difference by √|b|, which cancels as b → 0: hence the series.
* the expected depth ∫ σ T t dt is the same formula with "colour" c(t) = t (linear too).

Nothing here is estimated: the tests compare these against scipy quadrature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import yaml
from torch import Tensor

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs" / "volume1d"
PROFILES = ("fog", "wall", "glass")

# |b| = |m| h² / 2 below which F(a, b) uses the Taylor series in b. At 1e-3 the closed forms lose
# at most ~1/sqrt(|b|) ~ 30 ulps to cancellation, and the 5-term series' truncation error is
# |b|^5 / 5! < 1e-17: both sides of the switch are accurate to float64 rounding.
SLOPE_SERIES_MAX = 1e-3
SLOPE_SERIES_TERMS = 5  # k = 0..4 in Σ (-b)^k / k! · J_{2k}(a)
# J_n(a) by its power series for a ≤ this (alternating, cancellation ~e^a ulps: ~3e3 ulps at 8),
# by the upward recursion J_n = (n J_{n-1} - e^{-a}) / a above it (stable when a > n = 8).
J_SERIES_MAX = 8.0
J_SERIES_TERMS = 60  # 8^60 / 60! < 1e-27: the power series has converged for a ≤ J_SERIES_MAX


@dataclass(frozen=True)
class Profile1D:
    """Knots of a 1D volume: ``t`` [K] increasing, ``sigma`` [K] ≥ 0, ``rgb`` [K, 3] in [0, 1]."""

    name: str
    t: tuple
    sigma: tuple
    rgb: tuple

    def __post_init__(self):
        t, s, c = np.asarray(self.t, float), np.asarray(self.sigma, float), np.asarray(self.rgb)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"profile {self.name!r}: t must be a list of >= 2 knots, got {t}")
        if not np.all(np.diff(t) > 0):
            raise ValueError(f"profile {self.name!r}: t must be strictly increasing, got {t}")
        if s.shape != t.shape or np.any(s < 0):
            raise ValueError(f"profile {self.name!r}: sigma must be {t.size} values >= 0, got {s}")
        if c.shape != (t.size, 3) or np.any(c < 0) or np.any(c > 1):
            raise ValueError(
                f"profile {self.name!r}: rgb must be {t.size} RGB triples in [0, 1], got shape "
                f"{c.shape}"
            )

    @property
    def near(self) -> float:
        return float(self.t[0])

    @property
    def far(self) -> float:
        return float(self.t[-1])

    def tensors(self, dtype=torch.float64, device=None) -> tuple[Tensor, Tensor, Tensor]:
        """``(t [K], sigma [K], rgb [K, 3])`` as tensors."""
        kw = {"dtype": dtype, "device": device}
        return (
            torch.tensor(self.t, **kw),
            torch.tensor(self.sigma, **kw),
            torch.tensor(self.rgb, **kw),
        )


def load_profile(name_or_path: str | Path) -> Profile1D:
    """Read ``configs/volume1d/<name>.yaml`` (or a path to such a file)."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = CONFIG_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
        raise FileNotFoundError(f"no 1D volume {str(name_or_path)!r}; known profiles: {known}")
    with open(path) as f:
        d = yaml.safe_load(f)
    for key in ("t", "sigma", "rgb"):
        if key not in d:
            raise KeyError(f"1D volume file {path.name} lacks key {key!r} (needs t, sigma, rgb)")
    rgb = tuple(tuple(float(v) for v in row) for row in d["rgb"])
    return Profile1D(
        str(d.get("name", path.stem)), tuple(map(float, d["t"])), tuple(map(float, d["sigma"])), rgb
    )


def _check_knots(t_knots: Tensor, sigma: Tensor) -> None:
    if t_knots.ndim != 1 or sigma.shape != t_knots.shape:
        raise ValueError(
            f"t_knots {tuple(t_knots.shape)} and sigma {tuple(sigma.shape)} must both be [K]"
        )


def _segment(t_knots: Tensor, t: Tensor) -> tuple[Tensor, Tensor]:
    """Segment index ``[...]`` (clamped to 0..K-2) and offset s = t - t_a clamped to [0, h]."""
    k = torch.searchsorted(t_knots, t.detach().contiguous(), right=True) - 1
    k = k.clamp(0, t_knots.shape[0] - 2)
    h = (t_knots[1:] - t_knots[:-1])[k]
    s = torch.minimum((t - t_knots[k]).clamp_min(0.0), h)
    return k, s


def density_1d(t_knots: Tensor, sigma: Tensor, t: Tensor) -> Tensor:
    """σ(t) ``[...]``: linear between knots, 0 outside ``[t_knots[0], t_knots[-1]]``."""
    _check_knots(t_knots, sigma)
    k, s = _segment(t_knots, t)
    h = (t_knots[1:] - t_knots[:-1])[k]
    value = sigma[k] + (sigma[k + 1] - sigma[k]) * (s / h)
    inside = (t >= t_knots[0]) & (t <= t_knots[-1])
    return torch.where(inside, value, torch.zeros_like(value))


def color_1d(t_knots: Tensor, rgb: Tensor, t: Tensor) -> Tensor:
    """c(t) ``[..., 3]``: linear between knots, held constant outside them."""
    k, s = _segment(t_knots, t)
    h = (t_knots[1:] - t_knots[:-1])[k]
    w = (s / h)[..., None]
    return rgb[k] * (1.0 - w) + rgb[k + 1] * w


def knot_optical_depth(t_knots: Tensor, sigma: Tensor) -> Tensor:
    """Λ at the knots ``[K]`` (Λ(t_0) = 0): cumulative trapezoid, exact for linear σ."""
    _check_knots(t_knots, sigma)
    inc = 0.5 * (sigma[1:] + sigma[:-1]) * (t_knots[1:] - t_knots[:-1])
    return torch.cat([inc.new_zeros(1), torch.cumsum(inc, 0)])


def optical_depth_1d(t_knots: Tensor, sigma: Tensor, t: Tensor) -> Tensor:
    """Exact Λ(t) = ∫_0^t σ ``[...]`` (closed form, piecewise quadratic in t)."""
    lam_k = knot_optical_depth(t_knots, sigma)
    k, s = _segment(t_knots, t)
    h = (t_knots[1:] - t_knots[:-1])[k]
    m = (sigma[k + 1] - sigma[k]) / h
    return lam_k[k] + sigma[k] * s + 0.5 * m * s * s


def opacity_1d(t_knots: Tensor, sigma: Tensor, t: Tensor) -> Tensor:
    """Exact O(t) = 1 - exp(-Λ(t)) ``[...]``."""
    return -torch.expm1(-optical_depth_1d(t_knots, sigma, t))


class _Dawson(torch.autograd.Function):
    """Dawson's integral D(x) = e^{-x²} ∫_0^x e^{w²} dw (scipy value, analytic derivative
    D'(x) = 1 - 2 x D(x)). Used only by the exact reference colour."""

    @staticmethod
    def forward(ctx, x):
        from scipy.special import dawsn

        value = torch.from_numpy(np.asarray(dawsn(x.detach().cpu().double().numpy()))).to(x)
        ctx.save_for_backward(x, value)
        return value

    @staticmethod
    def backward(ctx, grad):
        x, value = ctx.saved_tensors
        return grad * (1.0 - 2.0 * x * value)


def _j_moments(a: Tensor, n_max: int) -> list[Tensor]:
    """J_n(a) = ∫_0^1 uⁿ e^{-a u} du for n = 0..n_max, each shaped like ``a``."""
    # Power series J_n = Σ_j (-a)^j / (j! (n + j + 1)), on a clamped into its domain.
    a_s = a.clamp(max=J_SERIES_MAX)
    j = torch.arange(J_SERIES_TERMS, dtype=a.dtype, device=a.device)
    log_fact = torch.lgamma(j + 1.0)
    # (-a)^j / j! without overflow: powers by repeated product.
    powers = torch.cumprod(
        torch.cat(
            [
                torch.ones_like(a_s)[..., None],
                (-a_s)[..., None].expand(*a.shape, J_SERIES_TERMS - 1),
            ],
            -1,
        ),
        -1,
    )
    coef = powers * torch.exp(-log_fact)
    series = [(coef / (n + j + 1.0)).sum(-1) for n in range(n_max + 1)]
    # Upward recursion from J_0 = (1 - e^{-a}) / a, on a clamped into its domain.
    a_r = a.clamp(min=J_SERIES_MAX)
    e = torch.exp(-a_r)
    rec = [-torch.expm1(-a_r) / a_r]
    for n in range(1, n_max + 1):
        rec.append((n * rec[-1] - e) / a_r)
    use_series = a <= J_SERIES_MAX
    return [torch.where(use_series, s, r) for s, r in zip(series, rec, strict=True)]


def segment_f(a: Tensor, b: Tensor) -> Tensor:
    """F(a, b) = ∫_0^1 exp(-a u - b u²) du, for a ≥ 0 and a + 2b ≥ 0 (σ ≥ 0 at both ends).

    Closed form in three regimes (see the module docstring); each branch is evaluated on inputs
    clamped into its own domain so that ``torch.where`` never meets an inf/NaN (values or grads).
    """
    # b > 0: F = √π / (2√b) · [erfcx(x0) - e^{-(a+b)} erfcx(x1)], x0 = a / (2√b), x1 = x0 + √b.
    bp = b.clamp(min=SLOPE_SERIES_MAX)
    rb = torch.sqrt(bp)
    x0 = a / (2.0 * rb)
    f_pos = (math.sqrt(math.pi) / (2.0 * rb)) * (
        torch.special.erfcx(x0) - torch.exp(-(a + bp)) * torch.special.erfcx(x0 + rb)
    )
    # b < 0, β = -b: F = [D(v0) - e^{-(a+b)} D(v1)] / √β, v0 = a / (2√β), v1 = v0 - √β.
    beta = (-b).clamp(min=SLOPE_SERIES_MAX)
    rbeta = torch.sqrt(beta)
    v0 = a / (2.0 * rbeta)
    f_neg = (_Dawson.apply(v0) - torch.exp(-(a - beta)) * _Dawson.apply(v0 - rbeta)) / rbeta
    # |b| small: Σ_k (-b)^k / k! J_{2k}(a).
    bs = b.clamp(-SLOPE_SERIES_MAX, SLOPE_SERIES_MAX)
    moments = _j_moments(a, 2 * (SLOPE_SERIES_TERMS - 1))
    f_ser = sum(
        ((-bs) ** k / math.factorial(k)) * moments[2 * k] for k in range(SLOPE_SERIES_TERMS)
    )
    return torch.where(
        b > SLOPE_SERIES_MAX, f_pos, torch.where(b < -SLOPE_SERIES_MAX, f_neg, f_ser)
    )


def exact_render(t_knots: Tensor, sigma: Tensor, rgb: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Exact ``(C [3], opacity [], depth [])`` over ``[t_knots[0], t_knots[-1]]`` (closed form).

    C = ∫ σ T c dt, opacity = 1 - exp(-Λ(t_far)), depth = ∫ σ T t dt (not normalised), all
    differentiable in ``sigma`` and ``rgb``.

    Example:
        >>> t = torch.tensor([0.0, 1.0], dtype=torch.float64)
        >>> s = torch.tensor([2.0, 2.0], dtype=torch.float64)
        >>> c = torch.tensor([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]], dtype=torch.float64)
        >>> exact_render(t, s, c)[0]   # 1 - exp(-2)
        tensor([0.8647, 0.8647, 0.8647], dtype=torch.float64)
    """
    _check_knots(t_knots, sigma)
    if rgb.shape != (t_knots.shape[0], 3):
        raise ValueError(f"rgb must be [K={t_knots.shape[0]}, 3], got {tuple(rgb.shape)}")
    h = t_knots[1:] - t_knots[:-1]
    a = sigma[:-1] * h
    b = 0.5 * (sigma[1:] - sigma[:-1]) * h
    d_lam = a + b
    t_a = torch.exp(-knot_optical_depth(t_knots, sigma)[:-1])  # transmittance at segment starts
    g = segment_f(a, b) - torch.exp(-d_lam)
    absorbed = -torch.expm1(-d_lam)

    def integrate(values: Tensor) -> Tensor:  # values [K, c] linear per segment
        v_a, v_b = values[:-1], values[1:]
        return (t_a[:, None] * (v_a * absorbed[:, None] + (v_b - v_a) * g[:, None])).sum(0)

    color = integrate(rgb)
    depth = integrate(t_knots[:, None])[0]
    opacity = -torch.expm1(-d_lam.sum())
    return color, opacity, depth


def p_of_t(t_knots: Tensor, sigma: Tensor, t: Tensor) -> Tensor:
    """The termination density p(t) = σ(t)·T(t) ``[...]`` (for plots)."""
    return density_1d(t_knots, sigma, t) * torch.exp(-optical_depth_1d(t_knots, sigma, t))


__all__ = [
    "CONFIG_DIR",
    "PROFILES",
    "Profile1D",
    "load_profile",
    "density_1d",
    "color_1d",
    "knot_optical_depth",
    "optical_depth_1d",
    "opacity_1d",
    "segment_f",
    "exact_render",
    "p_of_t",
    "SLOPE_SERIES_MAX",
    "SLOPE_SERIES_TERMS",
    "J_SERIES_MAX",
    "J_SERIES_TERMS",
]
