"""The integrator contract: ``render(field, rays, near, far, *, train, generator) -> RenderOut``
for integrators that march rays, ``render_image(field, camera, *, train, generator)`` for those
that draw whole images (:class:`ImageIntegrator`, ``renders_images = True``: the rasterisers)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from nvsbench.methods.camera import Camera
from nvsbench.methods.fields.base import POINT_QUERIES, answers_point_queries
from nvsbench.methods.rays import Rays


@dataclass
class RenderOut:
    """What every integrator returns for a batch of rays.

    Attributes:
        rgb: ``[n_rays, 3]`` accumulated colour Σ w_i c_i, *without* any background
            (the harness composites ``rgb + (1 - opacity) * background``).
        opacity: ``[n_rays]`` accumulated alpha, in [0, 1].
        depth: ``[n_rays]`` expected termination distance Σ w_i t_i (not normalised by opacity).
        density_evals: total density evaluations spent on the batch (a ``forward`` call counts
            one density and one colour evaluation per point).
        color_evals: total colour evaluations spent on the batch.
        n_rays: rays in the batch, so counts per ray are ``density_evals / n_rays``.
        aux_rgb: extra predictions ``[n_rays, 3]`` (background-free) the trainer also
            supervises, e.g. the coarse pass of hierarchical sampling.
        aux_opacity: ``[n_rays]`` opacity of each ``aux_rgb`` entry (same order), used to
            composite it on the background.
        extras: anything else for analysis (sample positions, weights); never supervised.
    """

    rgb: Tensor
    opacity: Tensor
    depth: Tensor
    density_evals: int
    color_evals: int
    n_rays: int
    aux_rgb: list[Tensor] = field(default_factory=list)
    aux_opacity: list[Tensor] = field(default_factory=list)
    extras: dict = field(default_factory=dict)

    @property
    def density_evals_per_ray(self) -> float:
        return self.density_evals / max(self.n_rays, 1)

    @property
    def color_evals_per_ray(self) -> float:
        return self.color_evals / max(self.n_rays, 1)


class Integrator:
    """Base class. Subclasses implement :meth:`render`; the maths lives in pure functions."""

    name: str = "integrator"
    # True: draws whole images from a camera (render_image) and cannot render ray batches; the
    # training loop then trains on whole images and evaluation renders views from cameras.
    renders_images: bool = False

    def missing_capabilities(self, field) -> list[str]:
        """The capabilities (protocol names, :mod:`methods.fields.base`) this integrator
        needs and ``field`` (an instance or a class) lacks; empty when they pair. Default: a
        ray integrator needs point queries (``density`` / ``forward``)."""
        return [] if answers_point_queries(field) else [POINT_QUERIES]

    def prepare(self) -> float:
        """Compile what the integrator compiles (its kernels), called before a training clock
        starts; returns the seconds it took. Default: nothing to compile, 0."""
        return 0.0

    def render(
        self,
        field,
        rays: Rays,
        near: Tensor,
        far: Tensor,
        *,
        train: bool,
        generator: torch.Generator | None = None,
    ) -> RenderOut:
        """Render ``rays`` on ``[near, far]`` (each ``[n_rays]``) through ``field``.

        ``train`` selects stochastic sampling (jitter) where the estimator has it; with
        ``train=False`` renders are deterministic. ``generator`` supplies all randomness.
        """
        raise NotImplementedError


class ImageIntegrator(Integrator):
    """An integrator that draws whole images from a camera (``renders_images = True``).

    :meth:`render_image` returns a :class:`RenderOut` over the image's pixels in row-major
    order (``n_rays = H * W``; evaluation counts per pixel). :meth:`render` of ray batches is
    refused with a message: such an integrator needs the camera, not rays.
    """

    renders_images = True

    def missing_capabilities(self, field) -> list[str]:
        return []

    def render(self, field, rays, near, far, *, train, generator=None) -> RenderOut:
        raise TypeError(
            f"integrator {self.name!r} renders whole images from a camera "
            "(render_image(field, camera)); it cannot render a batch of rays"
        )

    def render_image(
        self,
        field,
        camera: Camera,
        *,
        train: bool,
        generator: torch.Generator | None = None,
    ) -> RenderOut:
        raise NotImplementedError
