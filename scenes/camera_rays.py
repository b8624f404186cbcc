"""Ray generation in the convention of :mod:`nvsbench.scenes.cameras` (torch).

Kept apart from the numpy camera code so scene generation does not import torch; the
methods, training and evaluation import these through either module.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

# A ray whose direction component is below this magnitude is treated as parallel to the slab
# planes in :func:`ray_aabb` (its inverse would overflow).
PARALLEL_EPS = 1e-12


def pixel_directions_camera(height: int, width: int, focal: float, dtype=torch.float32) -> Tensor:
    """Unnormalised camera-frame directions ``[H, W, 3]`` through the pixel centres (z = −1)."""
    j, i = torch.meshgrid(
        torch.arange(height, dtype=torch.float64) + 0.5,
        torch.arange(width, dtype=torch.float64) + 0.5,
        indexing="ij",
    )
    dirs = torch.stack(
        [(i - 0.5 * width) / focal, -(j - 0.5 * height) / focal, -torch.ones_like(i)], dim=-1
    )
    return dirs.to(dtype)


def generate_rays(
    c2w: Tensor | np.ndarray, height: int, width: int, focal: float, dtype=torch.float32
) -> tuple[Tensor, Tensor]:
    """Rays through every pixel centre of one or more cameras.

    Args:
        c2w: ``[4, 4]`` or ``[n_cams, 4, 4]`` camera-to-world matrices (OpenGL convention).
        height, width: image size in pixels.
        focal: focal length in pixels.

    Returns:
        ``(origins, directions)``, each ``[H, W, 3]`` (or ``[n_cams, H, W, 3]``); directions
        are unit length. Row ``j`` column ``i`` is the ray through pixel centre
        ``(i + 0.5, j + 0.5)``.

    Example:
        >>> o, d = generate_rays(torch.eye(4), 2, 2, focal=1.0)
        >>> d[0, 0]  # top-left pixel looks left, up and forward
        tensor([-0.4082,  0.4082, -0.8165])
    """
    c2w = torch.as_tensor(c2w, dtype=torch.float64)
    if c2w.shape[-2:] != (4, 4):
        raise ValueError(f"c2w must be [..., 4, 4], got {tuple(c2w.shape)}")
    dirs_cam = pixel_directions_camera(height, width, focal, dtype=torch.float64)
    rot = c2w[..., None, None, :3, :3]  # [..., 1, 1, 3, 3]
    dirs = (rot @ dirs_cam[..., None])[..., 0]
    dirs = dirs / dirs.norm(dim=-1, keepdim=True)
    origins = c2w[..., None, None, :3, 3].expand(dirs.shape)
    return origins.to(dtype).contiguous(), dirs.to(dtype).contiguous()


def ray_aabb(origins: Tensor, directions: Tensor, aabb: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Slab intersection of rays with an axis-aligned box.

    Args:
        origins, directions: ``[n_rays, 3]``.
        aabb: ``[2, 3]`` (min corner, max corner).

    Returns:
        ``(t_near, t_far, hit)``, each ``[n_rays]``. ``t_near`` is clamped to ≥ 0 (a camera
        inside the box starts at its centre). For rays that miss, ``hit`` is False and
        ``t_near == t_far`` so the interval is empty.
    """
    aabb = torch.as_tensor(aabb, dtype=origins.dtype, device=origins.device)
    safe = torch.where(
        directions.abs() < PARALLEL_EPS, torch.full_like(directions, PARALLEL_EPS), directions
    )
    inv = 1.0 / safe
    t0 = (aabb[0] - origins) * inv
    t1 = (aabb[1] - origins) * inv
    t_near = torch.minimum(t0, t1).amax(dim=-1).clamp_min(0.0)
    t_far = torch.maximum(t0, t1).amin(dim=-1)
    hit = t_far > t_near
    t_far = torch.where(hit, t_far, t_near)
    return t_near, t_far, hit
