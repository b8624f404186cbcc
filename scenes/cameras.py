"""Cameras: intrinsics, poses and ray generation, in one convention.

Convention (NeRF Blender / OpenGL): a pose is a camera-to-world matrix ``[4, 4]``; the camera
looks down its −Z axis with +Y up and +X right; ``focal = 0.5 * W / tan(0.5 * camera_angle_x)``
(square pixels, principal point at the image centre); pixel ``(i, j)`` (column, row) has its
centre at ``(i + 0.5, j + 0.5)``. Rays are returned with unit-length directions, so a ray
parameter ``t`` is a Euclidean distance from the camera centre.

Every consumer — the renderer checks, training, evaluation — generates rays through
:func:`generate_rays`, so the convention lives in exactly one place.

This module is numpy only, so generating a scene (``nvs-scene``) never imports torch (most of
a cold start; docs/design.md §11). The torch ray functions — :func:`generate_rays`,
:func:`ray_aabb`, :func:`pixel_directions_camera` and ``PARALLEL_EPS`` — live in
:mod:`nvsbench.scenes.camera_rays` and are importable from here too: the first access loads
that module (and torch).
"""

from __future__ import annotations

import importlib
import math

import numpy as np

# Names served from nvsbench.scenes.camera_rays on first access (PEP 562), so
# ``from nvsbench.scenes.cameras import generate_rays`` keeps working without making every
# importer of this module pay for torch.
_TORCH_NAMES = ("PARALLEL_EPS", "generate_rays", "pixel_directions_camera", "ray_aabb")


def __getattr__(name: str):
    if name in _TORCH_NAMES:
        return getattr(importlib.import_module("nvsbench.scenes.camera_rays"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def focal_from_fov(width: int, camera_angle_x: float) -> float:
    """Focal length in pixels from the horizontal field of view (radians)."""
    if not 0.0 < camera_angle_x < math.pi:
        raise ValueError(f"camera_angle_x must be in (0, pi) radians, got {camera_angle_x}")
    return 0.5 * width / math.tan(0.5 * camera_angle_x)


def fov_from_focal(width: int, focal: float) -> float:
    """Horizontal field of view (radians) from a focal length in pixels."""
    return 2.0 * math.atan(0.5 * width / focal)


# Decimal places every pose entry, ``camera_angle_x`` and the focal length of a generated
# dataset are rounded to before they are rendered and written (scenes/generate.py), so the
# bytes of ``transforms_*.json`` do not depend on the CPU: a last-bit difference in the trig
# (libm has CPU-dependent code paths) moves a value across a rounding boundary only when it
# lies within that bit of one, about 2e-7 per value at 9 decimals (docs/design.md §12). The
# grid, 1e-9, is far below float32's resolution, which is what the renderer and training see.
POSE_DECIMALS = 9


def round_fixed(values, decimals: int = POSE_DECIMALS) -> np.ndarray:
    """``values`` as float64 rounded to ``decimals`` places: Python's correctly rounded
    decimal rounding, element by element (no SIMD kernel), with ``-0.0`` written as ``0.0``."""
    a = np.asarray(values, dtype=np.float64)
    flat = [round(float(x), decimals) + 0.0 for x in a.ravel()]
    return np.array(flat, dtype=np.float64).reshape(a.shape)


def _sub(a, b) -> tuple[float, float, float]:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a) -> tuple[float, float, float]:
    n = math.sqrt(_dot(a, a))
    return (a[0] / n, a[1] / n, a[2] / n)


def look_at(eye: np.ndarray, target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world ``[4, 4]`` for a camera at ``eye`` looking at ``target`` (−Z forward).

    ``up`` is the world up direction (Blender scenes are Z-up). If the view direction is
    parallel to ``up`` another up vector is used so the pose stays well defined.

    Computed on Python floats (IEEE-754 ``+ - * /`` and ``sqrt``, each correctly rounded, in a
    fixed order), not NumPy's ``norm`` / ``cross``: those dispatch to BLAS and SIMD kernels
    that differ between CPUs in their last bits, while this gives one result on every machine.
    """
    eye, target, up = (tuple(float(v) for v in np.asarray(x).ravel()) for x in (eye, target, up))
    back = _sub(eye, target)  # camera +Z points away from what it looks at
    if _dot(back, back) == 0.0:
        raise ValueError("look_at: eye and target coincide")
    back = _unit(back)
    if abs(_dot(back, _unit(up))) > 1.0 - 1e-9:
        up = (0.0, 1.0, 0.0) if abs(back[1]) < 0.9 else (1.0, 0.0, 0.0)
    right = _unit(_cross(up, back))
    cam_up = _cross(back, right)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, cam_up, back, eye
    return c2w


def sphere_point(radius: float, azimuth: float, elevation: float) -> np.ndarray:
    """Point on a Z-up sphere: azimuth around +Z from +X, elevation above the XY plane.

    Scalar ``math`` functions (the platform libm), never NumPy's array trig, whose SIMD kernels
    differ between CPUs in the last bits.
    """
    ce = math.cos(elevation)
    return np.array(
        [
            radius * (ce * math.cos(azimuth)),
            radius * (ce * math.sin(azimuth)),
            radius * math.sin(elevation),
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
