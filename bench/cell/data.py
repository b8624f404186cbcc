"""Training and evaluation data as rays: one place that turns a dataset split into rays.

The background rule of the evaluation protocol (docs/design.md §3) lives here: images hold straight
alpha and are composited on white as ``rgb * a + (1 - a)``; the rendered colour of a ray is
composited the same way, ``rgb + (1 - opacity)``, because integrators return colour that is
already weighted by opacity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from nvsbench.methods.camera import Camera
from nvsbench.methods.rays import Rays
from nvsbench.scenes.cameras import generate_rays, ray_aabb

WHITE = 1.0


def composite_background(rgba: np.ndarray | Tensor, background: float = WHITE):
    """Straight-alpha RGBA ``[..., 4]`` composited on a constant background → ``[..., 3]``."""
    rgb, a = rgba[..., :3], rgba[..., 3:4]
    return rgb * a + (1.0 - a) * background


def composite_render(rgb: Tensor, opacity: Tensor, background: float = WHITE) -> Tensor:
    """Opacity-weighted rendered colour ``[n, 3]`` (as integrators return it) on a background."""
    return rgb + (1.0 - opacity[..., None]) * background


@dataclass
class CameraSet:
    """The cameras of a split's images: ``poses [n_images, 4, 4]`` camera-to-world (OpenGL),
    one ``focal`` in pixels and the image size."""

    poses: Tensor
    focal: float
    height: int
    width: int

    def camera(self, k: int) -> Camera:
        return Camera(self.poses[k], self.focal, self.width, self.height)

    def to(self, device) -> CameraSet:
        return CameraSet(self.poses.to(device), self.focal, self.height, self.width)


@dataclass
class RayBatch:
    """All rays of a split, flattened: ``n = n_images * H * W``.

    Attributes:
        rays: origins / directions ``[n, 3]``.
        near, far: ``[n]`` from clipping against the scene box (empty interval on a miss).
        rgb: ``[n, 3]`` target colour composited on white.
        alpha: ``[n]`` target alpha.
        image_shape: ``(n_images, H, W)``.
        cameras: the images' cameras, for integrators that draw whole images (None: rays
            without cameras).
        pixels: ``[n]`` each ray's pixel, ``k * H * W + row * W + column`` of image ``k`` of
            ``cameras`` (None with no cameras); kept through :meth:`index`, so any subset of
            rays can be drawn by rendering the images it comes from.
    """

    rays: Rays
    near: Tensor
    far: Tensor
    rgb: Tensor
    alpha: Tensor
    image_shape: tuple[int, int, int]
    cameras: CameraSet | None = None
    pixels: Tensor | None = None

    def __len__(self) -> int:
        return self.near.shape[0]

    def index(self, idx) -> RayBatch:
        return RayBatch(
            self.rays.index(idx),
            self.near[idx],
            self.far[idx],
            self.rgb[idx],
            self.alpha[idx],
            self.image_shape,
            self.cameras,
            None if self.pixels is None else self.pixels[idx],
        )

    def image(self, k: int) -> RayBatch:
        """The rays of image ``k`` (row-major pixels)."""
        _, h, w = self.image_shape
        return self.index(slice(k * h * w, (k + 1) * h * w))

    def camera(self, k: int) -> Camera:
        """The camera of image ``k``; a ``ValueError`` when these rays carry none."""
        if self.cameras is None:
            raise ValueError("these rays carry no cameras: build them with rays_from_images")
        return self.cameras.camera(k)

    def to(self, device) -> RayBatch:
        return RayBatch(
            Rays(self.rays.origins.to(device), self.rays.directions.to(device)),
            self.near.to(device),
            self.far.to(device),
            self.rgb.to(device),
            self.alpha.to(device),
            self.image_shape,
            None if self.cameras is None else self.cameras.to(device),
            None if self.pixels is None else self.pixels.to(device),
        )


def rays_from_images(
    images: np.ndarray, poses: np.ndarray, focal: float, aabb: np.ndarray
) -> RayBatch:
    """Rays and white-composited targets for ``images`` ``[N, H, W, 4]`` (straight alpha).

    Args:
        images: float RGBA in [0, 1], ``[N, H, W, 4]``.
        poses: camera-to-world ``[N, 4, 4]``.
        focal: pixels.
        aabb: scene box ``[2, 3]``; near / far come from it, never from constants.
    """
    images = np.asarray(images, dtype=np.float32)
    if images.ndim != 4 or images.shape[-1] != 4:
        raise ValueError(f"images must be [N, H, W, 4] RGBA, got {images.shape}")
    n, h, w, _ = images.shape
    origins, dirs = generate_rays(torch.as_tensor(np.asarray(poses)), h, w, focal)
    origins, dirs = origins.reshape(-1, 3), dirs.reshape(-1, 3)
    near, far, _ = ray_aabb(origins, dirs, torch.as_tensor(np.asarray(aabb), dtype=torch.float32))
    rgba = torch.from_numpy(images.reshape(-1, 4))
    cameras = CameraSet(torch.as_tensor(np.asarray(poses), dtype=torch.float32), float(focal), h, w)
    return RayBatch(
        Rays(origins, dirs),
        near,
        far,
        composite_background(rgba),
        rgba[:, 3].clone(),
        (n, h, w),
        cameras,
        torch.arange(n * h * w),
    )
