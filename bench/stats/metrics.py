"""Image metrics and the evaluation protocol they belong to.

The protocol (docs/design.md §3) is named and versioned in :data:`PROTOCOL`, and every result
records it: images are composited on white as ``rgb·a + (1 − a)``, clamped to [0, 1] and
quantised to uint8 exactly as they are saved to PNG (:func:`quantize_uint8`), then compared on
[0, 1] with PSNR and SSIM, and with LPIPS where its weights are on disk. Recomputing the
metrics from saved PNGs gives the recorded numbers.

SSIM is scikit-image's ``structural_similarity`` with Wang et al.'s Gaussian window
(:data:`SSIM_KWARGS`); :func:`ssim_reference` is an independent textbook implementation that the
tests check it against.
"""

from __future__ import annotations

import math

import numpy as np
from skimage.metrics import structural_similarity

# SSIM settings (Wang et al. 2004): Gaussian window sigma 1.5 (11 taps), K1 = 0.01, K2 = 0.03,
# population (not sample) covariance, data range 1 for images on [0, 1].
SSIM_SIGMA = 1.5
SSIM_WINDOW = 11
SSIM_K1 = 0.01
SSIM_K2 = 0.03
SSIM_KWARGS = {
    "gaussian_weights": True,
    "sigma": SSIM_SIGMA,
    "use_sample_covariance": False,
    "data_range": 1.0,
    "channel_axis": -1,
}
UINT8_MAX = 255.0

# Written into every record as it stands (the LPIPS line names the module's path of the day the
# protocol was fixed, now bench/stats/lpips.py): records compare equal across versions.
PROTOCOL = {
    "name": "nvsbench-white-uint8-v1",
    "background": "white: composite = rgb*a + (1-a), straight alpha, on floats in [0, 1]",
    "quantisation": "clamp to [0, 1], round(x * 255) to uint8 (as saved to PNG), then / 255; "
    "ground truth composited and quantised the same way",
    "psnr": "-10 * log10(MSE) over all pixels and the 3 RGB channels, images on [0, 1]",
    "ssim": "skimage.metrics.structural_similarity(gaussian_weights=True, sigma=1.5, "
    "use_sample_covariance=False, data_range=1.0, channel_axis=-1), mean over channels",
    "lpips": "LPIPS v0.1 (Zhang et al. 2018; the lpips package's network, AlexNet backbone unless "
    "$NVSBENCH_LPIPS_NET says vgg) of the saved uint8 images on white, mapped to [-1, 1] as "
    "2 * x / 255 - 1; only where its weights are on disk (bench/stats/lpips.py), never "
    "downloaded; otherwise null with the reason in metrics.lpips_reason",
}


def quantize_uint8(img: np.ndarray) -> np.ndarray:
    """Float image in [0, 1] → uint8: clamp, ``round(x * 255)`` (half to even, as numpy rounds)."""
    x = np.asarray(img, dtype=np.float64)
    if not np.isfinite(x).all():
        raise ValueError("quantize_uint8: image contains NaN or inf")
    return np.round(np.clip(x, 0.0, 1.0) * UINT8_MAX).astype(np.uint8)


def _check_pair(pred: np.ndarray, gt: np.ndarray, fn: str) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"{fn}: pred {pred.shape} and gt {gt.shape} differ in shape")
    if pred.ndim != 3 or pred.shape[-1] != 3:
        raise ValueError(f"{fn}: expected [H, W, 3] images, got {pred.shape}")
    return pred, gt


def psnr(pred: np.ndarray, gt: np.ndarray) -> float:
    """PSNR in dB of float ``[H, W, 3]`` images on [0, 1]; ``inf`` when they are equal."""
    pred, gt = _check_pair(pred, gt, "psnr")
    mse = float(np.mean((pred - gt) ** 2))
    return math.inf if mse == 0.0 else -10.0 * math.log10(mse)


def ssim(pred: np.ndarray, gt: np.ndarray) -> float:
    """SSIM of float ``[H, W, 3]`` images on [0, 1] (scikit-image, :data:`SSIM_KWARGS`).

    Images must be at least ``SSIM_WINDOW`` pixels on each side.
    """
    pred, gt = _check_pair(pred, gt, "ssim")
    if min(pred.shape[:2]) < SSIM_WINDOW:
        raise ValueError(
            f"ssim: images must be at least {SSIM_WINDOW}px per side, got {pred.shape[:2]}"
        )
    return float(structural_similarity(pred, gt, **SSIM_KWARGS))


def gaussian_window(size: int = SSIM_WINDOW, sigma: float = SSIM_SIGMA) -> np.ndarray:
    """Normalised ``[size, size]`` Gaussian window."""
    x = np.arange(size, dtype=np.float64) - (size - 1) / 2.0
    g = np.exp(-0.5 * (x / sigma) ** 2)
    w = np.outer(g, g)
    return w / w.sum()


def ssim_reference(pred: np.ndarray, gt: np.ndarray, data_range: float = 1.0) -> float:
    """Textbook SSIM (Wang et al. 2004), the slow reference for :func:`ssim`.

    For every 11×11 window lying entirely inside the image (the "valid" region — the same
    pixels scikit-image averages after cropping its border), weighted local means, variances
    and covariance with a normalised Gaussian (sigma 1.5), population normalisation, then
    ``((2 μx μy + C1)(2 σxy + C2)) / ((μx² + μy² + C1)(σx² + σy² + C2))``, averaged over windows
    and then over channels.
    """
    pred, gt = _check_pair(pred, gt, "ssim_reference")
    w = gaussian_window()
    c1, c2 = (SSIM_K1 * data_range) ** 2, (SSIM_K2 * data_range) ** 2
    values = []
    for c in range(pred.shape[-1]):
        xw = np.lib.stride_tricks.sliding_window_view(pred[..., c], w.shape)  # [h, w, 11, 11]
        yw = np.lib.stride_tricks.sliding_window_view(gt[..., c], w.shape)
        mx = np.einsum("ijkl,kl->ij", xw, w)
        my = np.einsum("ijkl,kl->ij", yw, w)
        vx = np.einsum("ijkl,kl->ij", (xw - mx[..., None, None]) ** 2, w)
        vy = np.einsum("ijkl,kl->ij", (yw - my[..., None, None]) ** 2, w)
        cxy = np.einsum("ijkl,kl->ij", (xw - mx[..., None, None]) * (yw - my[..., None, None]), w)
        s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
        values.append(s.mean())
    return float(np.mean(values))


def image_metrics(pred_uint8: np.ndarray, gt_uint8: np.ndarray) -> dict:
    """Metrics of one view under :data:`PROTOCOL`, from uint8 ``[H, W, 3]`` images (as saved)."""
    for name, a in (("pred_uint8", pred_uint8), ("gt_uint8", gt_uint8)):
        if np.asarray(a).dtype != np.uint8:
            raise TypeError(
                f"image_metrics: {name} must be uint8 (quantised as saved to PNG), "
                f"got {np.asarray(a).dtype}; use quantize_uint8 first"
            )
    pred = np.asarray(pred_uint8, dtype=np.float64) / UINT8_MAX
    gt = np.asarray(gt_uint8, dtype=np.float64) / UINT8_MAX
    return {"psnr": psnr(pred, gt), "ssim": ssim(pred, gt)}


def lpips_available() -> bool:
    """Whether LPIPS can be computed: its backbone and linear-head weights are on disk
    (:func:`nvsbench.bench.stats.lpips.weight_files`; the protocol never downloads)."""
    from nvsbench.bench.stats.lpips import load_lpips

    return load_lpips()[0] is not None
