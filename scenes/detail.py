"""How much fine detail a scene's images carry: two numbers per dataset split, no torch.

Both are computed on the white-composited colour ``rgb·a + (1 − a)`` (what the benchmark scores):

- **Gradient energy**: the mean over pixels and channels of ``|∂x I|² + |∂y I|²`` with forward
  differences (``[H, W - 1]`` and ``[H - 1, W]`` terms, each averaged). Fine texture, thin
  parts and many edges raise it.
- **Down-up PSNR**: the PSNR of each image against its bilinear 2× down- then up-sampling
  (2×2 box average, which is bilinear at factor 2 with half-pixel centres, then bilinear
  up-sampling with half-pixel centres and clamped edges). Detail finer than two pixels is lost
  on the way, so a lower PSNR means more fine detail: a scene a field could fit at half
  resolution scores high.

``python -m nvsbench.scenes.detail DATASET_DIR...`` prints both for each dataset's test split.
"""

from __future__ import annotations

import sys

import numpy as np

# Resampling factor of the down-up test (the images must have even sides).
DOWN_FACTOR = 2
# PSNR's peak signal for images in [0, 1].
PEAK = 1.0


def composite_white(rgba: np.ndarray) -> np.ndarray:
    """``[..., H, W, 4]`` straight-alpha RGBA → ``[..., H, W, 3]`` over a white background."""
    rgba = np.asarray(rgba, dtype=np.float64)
    a = rgba[..., 3:4]
    return rgba[..., :3] * a + (1.0 - a)


def gradient_energy(rgb: np.ndarray) -> float:
    """Mean ``|∂x I|² + |∂y I|²`` of ``[N, H, W, C]`` images (forward differences)."""
    rgb = np.asarray(rgb, dtype=np.float64)
    dx = np.diff(rgb, axis=-2)  # [N, H, W - 1, C]
    dy = np.diff(rgb, axis=-3)  # [N, H - 1, W, C]
    return float(np.mean(dx**2) + np.mean(dy**2))


def downsample2(rgb: np.ndarray) -> np.ndarray:
    """``[N, H, W, C]`` → ``[N, H/2, W/2, C]`` by 2×2 box averaging."""
    n, h, w, c = rgb.shape
    if h % DOWN_FACTOR or w % DOWN_FACTOR:
        raise ValueError(f"image sides must be even for the 2x down-up test, got {h}x{w}")
    return rgb.reshape(n, h // 2, 2, w // 2, 2, c).mean(axis=(2, 4))


def _upsample_axis(x: np.ndarray, axis: int) -> np.ndarray:
    """Bilinear 2× along ``axis`` with half-pixel centres: output pixel ``2k`` sits at
    ``k − 1/4`` and ``2k + 1`` at ``k + 1/4`` in input pixels; the edges are clamped."""
    x = np.moveaxis(x, axis, 0)
    prev = np.concatenate([x[:1], x[:-1]])
    nxt = np.concatenate([x[1:], x[-1:]])
    out = np.empty((2 * len(x), *x.shape[1:]), dtype=x.dtype)
    out[0::2] = 0.75 * x + 0.25 * prev
    out[1::2] = 0.75 * x + 0.25 * nxt
    return np.moveaxis(out, 0, axis)


def upsample2(rgb: np.ndarray) -> np.ndarray:
    """``[N, h, w, C]`` → ``[N, 2h, 2w, C]``, bilinear with half-pixel centres."""
    return _upsample_axis(_upsample_axis(rgb, 1), 2)


def down_up_psnr(rgb: np.ndarray) -> float:
    """Mean over images of the PSNR of ``[N, H, W, C]`` images against their 2× down-up."""
    rgb = np.asarray(rgb, dtype=np.float64)
    mse = np.mean((upsample2(downsample2(rgb)) - rgb) ** 2, axis=(1, 2, 3))
    return float(np.mean(10.0 * np.log10(PEAK**2 / np.maximum(mse, 1e-12))))


def detail_measures(rgba: np.ndarray) -> dict[str, float]:
    """``{"gradient_energy", "down_up_psnr"}`` of straight-alpha ``[N, H, W, 4]`` views."""
    rgb = composite_white(rgba)
    return {"gradient_energy": gradient_energy(rgb), "down_up_psnr": down_up_psnr(rgb)}


def main(argv: list[str] | None = None) -> int:
    """Print the detail measures of each Blender-format dataset folder's test split."""
    from nvsbench.scenes.blender import load_blender

    folders = sys.argv[1:] if argv is None else argv
    if not folders:
        print("usage: python -m nvsbench.scenes.detail DATASET_DIR...", file=sys.stderr)
        return 2
    for folder in folders:
        try:
            m = detail_measures(load_blender(folder).split("test").images)
        except (OSError, KeyError, ValueError) as err:
            print(f"detail: cannot read {folder}: {err}", file=sys.stderr)
            return 1
        print(
            f"{folder}: gradient energy {m['gradient_energy']:.5f}, "
            f"2x down-up PSNR {m['down_up_psnr']:.2f} dB"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = [
    "composite_white",
    "detail_measures",
    "down_up_psnr",
    "downsample2",
    "gradient_energy",
    "upsample2",
]
