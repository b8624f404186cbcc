"""A pinhole camera: the geometry integrators that draw whole images take instead of rays.

The convention is :mod:`nvsbench.scenes.cameras`' (OpenGL): the camera looks down its −Z axis
with +Y up and +X right; pixel ``(i, j)`` (column, row) has its centre at image coordinates
``(i + 0.5, j + 0.5)`` and its ray is ``generate_rays``' row ``j`` column ``i``. The principal
point is the image centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from nvsbench.methods.rays import Rays

# OpenGL camera axes (x right, y up, looking down -z) -> the view frame projections use
# (x right, y down, z forward, depth = z).
GL_TO_VIEW = (1.0, -1.0, -1.0)


@dataclass(frozen=True)
class Camera:
    """One view: ``c2w`` ``[4, 4]`` camera-to-world (OpenGL), ``focal`` in pixels, image size.

    Methods give the world → view transform (``p_view = R x + t``, depth along +z) and the
    rays through every pixel centre (the same rays ``bench.cell.data.rays_from_images`` makes).
    """

    c2w: Tensor
    focal: float
    width: int
    height: int

    def __post_init__(self):
        if tuple(self.c2w.shape) != (4, 4):
            raise ValueError(f"c2w must be [4, 4], got {tuple(self.c2w.shape)}")
        if not (self.focal > 0 and self.width >= 1 and self.height >= 1):
            raise ValueError(
                f"focal > 0 and width, height >= 1 required, got "
                f"{self.focal}, {self.width}, {self.height}"
            )

    @property
    def center(self) -> Tensor:
        """Camera centre ``[3]`` in world space."""
        return self.c2w[:3, 3]

    @property
    def principal_point(self) -> tuple[float, float]:
        return 0.5 * self.width, 0.5 * self.height

    def world_to_view(self, dtype=None) -> tuple[Tensor, Tensor]:
        """``(R [3, 3], t [3])`` with ``p_view = R @ x + t`` in the view frame (x right, y
        down, z forward)."""
        c2w = self.c2w if dtype is None else self.c2w.to(dtype)
        flip = torch.tensor(GL_TO_VIEW, dtype=c2w.dtype, device=c2w.device)
        rot = flip[:, None] * c2w[:3, :3].T
        return rot, -rot @ c2w[:3, 3]

    def rays(self) -> Rays:
        """Unit rays through every pixel centre, row-major ``[H * W]``."""
        from nvsbench.scenes.camera_rays import generate_rays

        o, d = generate_rays(self.c2w, self.height, self.width, self.focal, dtype=self.c2w.dtype)
        return Rays(o.reshape(-1, 3), d.reshape(-1, 3))


__all__ = ["Camera"]
