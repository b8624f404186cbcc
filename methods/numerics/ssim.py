"""Differentiable SSIM of images (torch), as a training loss uses it.

The structural similarity of Wang et al. (2004) with an 11 × 11 Gaussian window (σ = 1.5),
``C1 = (0.01)²``, ``C2 = (0.03)²``, per channel; the windowed statistics come from a depthwise
convolution with zero padding, so the map has the image's size (what 3D Gaussian splatting's
loss averages). Its interior (windows wholly inside the image) equals the evaluation's
reference SSIM (``bench.stats.metrics.ssim_reference``).
"""

from __future__ import annotations

import torch
from torch import Tensor

WINDOW = 11
SIGMA = 1.5
K1, K2 = 0.01, 0.03


def gaussian_window(size: int = WINDOW, sigma: float = SIGMA, dtype=torch.float32, device=None):
    """Normalised ``[size, size]`` Gaussian window."""
    x = torch.arange(size, dtype=torch.float64, device=device) - (size - 1) / 2.0
    g = torch.exp(-0.5 * (x / sigma) ** 2)
    w = torch.outer(g, g)
    return (w / w.sum()).to(dtype)


def ssim_map(pred: Tensor, target: Tensor, data_range: float = 1.0) -> Tensor:
    """SSIM at every pixel of ``[H, W, C]`` images → ``[H, W, C]`` (zero-padded windows)."""
    if pred.shape != target.shape or pred.ndim != 3:
        raise ValueError(
            f"ssim_map: expected two [H, W, C] images of one shape, got "
            f"{tuple(pred.shape)} and {tuple(target.shape)}"
        )
    c = pred.shape[-1]
    w = gaussian_window(dtype=pred.dtype, device=pred.device)[None, None].expand(c, 1, -1, -1)
    x, y = pred.permute(2, 0, 1)[None], target.permute(2, 0, 1)[None]

    def filt(img):
        return torch.nn.functional.conv2d(img, w, padding=WINDOW // 2, groups=c)

    mx, my = filt(x), filt(y)
    vx = filt(x * x) - mx * mx
    vy = filt(y * y) - my * my
    cxy = filt(x * y) - mx * my
    c1, c2 = (K1 * data_range) ** 2, (K2 * data_range) ** 2
    s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))
    return s[0].permute(1, 2, 0)


def ssim(pred: Tensor, target: Tensor, data_range: float = 1.0) -> Tensor:
    """Mean of :func:`ssim_map` (a scalar, differentiable)."""
    return ssim_map(pred, target, data_range).mean()


__all__ = ["gaussian_window", "ssim", "ssim_map"]
