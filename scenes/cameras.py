"""Cameras: intrinsics, poses and ray generation, in one convention.

Convention (NeRF Blender / OpenGL): a pose is a camera-to-world matrix ``[4, 4]``; the camera
looks down its −Z axis with +Y up and +X right; ``focal = 0.5 * W / tan(0.5 * camera_angle_x)``
(square pixels, principal point at the image centre); pixel ``(i, j)`` (column, row) has its
centre at ``(i + 0.5, j + 0.5)``. Rays are returned with unit-length directions, so a ray
parameter ``t`` is a Euclidean distance from the camera centre.

Every consumer — the renderer checks, training, evaluation — generates rays through
:func:`generate_rays`, so the convention lives in exactly one place.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

# A ray whose direction component is below this magnitude is treated as parallel to the slab
# planes in :func:`ray_aabb` (its inverse would overflow).
PARALLEL_EPS = 1e-12


def focal_from_fov(width: int, camera_angle_x: float) -> float:
    """Focal length in pixels from the horizontal field of view (radians)."""
    if not 0.0 < camera_angle_x < math.pi:
        raise ValueError(f"camera_angle_x must be in (0, pi) radians, got {camera_angle_x}")
    return 0.5 * width / math.tan(0.5 * camera_angle_x)


def fov_from_focal(width: int, focal: float) -> float:
    """Horizontal field of view (radians) from a focal length in pixels."""
    return 2.0 * math.atan(0.5 * width / focal)


def look_at(eye: np.ndarray, target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world ``[4, 4]`` for a camera at ``eye`` looking at ``target`` (−Z forward).

    ``up`` is the world up direction (Blender scenes are Z-up). If the view direction is
    parallel to ``up`` another up vector is used so the pose stays well defined.
    """
    eye = np.asarray(eye, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64)
    back = eye - target  # camera +Z points away from what it looks at
    norm = np.linalg.norm(back)
    if norm == 0.0:
        raise ValueError("look_at: eye and target coincide")
    back /= norm
    if abs(np.dot(back, up / np.linalg.norm(up))) > 1.0 - 1e-9:
        up = np.array([0.0, 1.0, 0.0]) if abs(back[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    cam_up = np.cross(back, right)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, cam_up, back, eye
    return c2w


def sphere_point(radius: float, azimuth: float, elevation: float) -> np.ndarray:
    """Point on a Z-up sphere: azimuth around +Z from +X, elevation above the XY plane."""
    return radius * np.array(
        [
            math.cos(elevation) * math.cos(azimuth),
            math.cos(elevation) * math.sin(azimuth),
            math.sin(elevation),
        ]
    )


def hemisphere_poses(
    n: int,
    radius: float,
    rng: np.random.Generator,
    min_elevation_deg: float = 5.0,
    max_elevation_deg: float = 85.0,
) -> np.ndarray:
    """``[n, 4, 4]`` poses uniformly distributed (by area) on the upper hemisphere band.

    Elevations are drawn so the density is uniform on the sphere surface between
    ``min_elevation_deg`` and ``max_elevation_deg``; every camera looks at the origin.
    """
    lo, hi = math.sin(math.radians(min_elevation_deg)), math.sin(math.radians(max_elevation_deg))
    z = rng.uniform(lo, hi, size=n)
    az = rng.uniform(0.0, 2.0 * math.pi, size=n)
    return np.stack(
        [look_at(sphere_point(radius, a, math.asin(s))) for a, s in zip(az, z, strict=True)]
    )


def orbit_poses(n: int, radius: float, elevation_deg: float = 30.0) -> np.ndarray:
    """``[n, 4, 4]`` poses evenly spaced on a circular orbit at a fixed elevation."""
    el = math.radians(elevation_deg)
    return np.stack([look_at(sphere_point(radius, 2.0 * math.pi * k / n, el)) for k in range(n)])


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


def project_points(points: np.ndarray, c2w: np.ndarray, height: int, width: int, focal: float):
    """Project world points ``[n, 3]`` to pixel coordinates ``[n, 2]`` (x right, y down).

    Returns ``(pixels, depth)`` where ``depth`` is the distance along the camera's −Z axis.
    Inverse of :func:`generate_rays` for points in front of the camera.
    """
    w2c = np.linalg.inv(np.asarray(c2w, dtype=np.float64))
    pts = np.asarray(points, dtype=np.float64) @ w2c[:3, :3].T + w2c[:3, 3]
    depth = -pts[:, 2]
    x = focal * pts[:, 0] / depth + 0.5 * width
    y = -focal * pts[:, 1] / depth + 0.5 * height
    return np.stack([x, y], axis=-1), depth
