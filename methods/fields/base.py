"""The field interface every representation implements, and the capabilities a field may have
(docs/design.md §4).

A field maps points (and view directions) to density and colour. It never renders: the
integrators in :mod:`methods.integrators` call it, and know nothing about which field it is.
What an integrator may ask of a field beyond density and colour is explicit:

* :class:`Field` declares ``ray_bounds`` and ``occupied`` with defaults that claim nothing
  (the whole ``[near, far]``, no point known to be empty); fields with empty-space knowledge
  override them.
* :class:`ExactOpticalDepth` is a runtime-checkable protocol: a field whose density integrates
  in closed form along a ray gives Λ along rays and its inverse through
  ``optical_depth_along(rays) -> RayOpticalDepth``. Integrators test ``isinstance(field,
  ExactOpticalDepth)`` once per render, when they choose how to build opacity.
* :attr:`Field.point_queries` says whether ``density(x)`` / ``forward(x, d)`` can be asked at
  all: True for every field that is a function of points; the ray integrators need it
  (capability ``PointQueries``, :func:`answers_point_queries`).
* :class:`SplatGaussians` is a runtime-checkable protocol: a field made of 3D Gaussians hands
  them to the ``splat`` integrator (:class:`Splats`), which rasterises them.

:func:`has_capability` answers for a field instance or a field class alike, so a runner can
tell an incompatible field × integrator pair from the configs before it builds anything.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import torch
from torch import Tensor, nn

from nvsbench.methods.numerics.bisection import invert_bisection
from nvsbench.methods.rays import Rays


class CapabilityError(TypeError):
    """An integrator needs a capability the field does not have; the message names the field
    class, the integrator and the capability."""

    def __init__(self, field, integrator: str, capability: str, fix: str = ""):
        msg = (
            f"integrator {integrator!r} needs a field with {capability}; "
            f"{field_name(field)} does not implement it"
        )
        super().__init__(msg + (f" ({fix})" if fix else ""))
        self.field_class = field_name(field)
        self.integrator = integrator
        self.capability = capability


def check_points(x: Tensor, name: str = "x") -> None:
    """Raise a ``ValueError`` naming ``name`` unless ``x`` is ``[..., 3]``."""
    if x.shape[-1] != 3:
        raise ValueError(f"{name} must be [..., 3] points, got {tuple(x.shape)}")


def flat_points(x: Tensor, name: str = "x") -> Tensor:
    """``x`` ``[..., 3]`` checked and flattened to ``[n, 3]``."""
    check_points(x, name)
    return x.reshape(-1, 3)


class Field(nn.Module):
    """Base class for radiance fields.

    Required:
        ``density(x: [..., 3]) -> sigma [...]`` (σ ≥ 0) and
        ``forward(x: [..., 3], d: [..., 3]) -> (sigma [...], rgb [..., 3])`` (rgb in [0, 1],
        ``d`` unit view directions).

    Declared here with defaults that claim nothing, overridden by fields that know more:
        :meth:`ray_bounds` (the occupied part of each ray) and :meth:`occupied` (points where
        σ is guaranteed 0). Integrators call both on every field.

    Optional capabilities (protocols, checked with ``isinstance``): :class:`ExactOpticalDepth`,
    :class:`SplatGaussians`. ``point_queries = False`` marks a field whose ``density`` /
    ``forward`` are not available, so that ray integrators report it instead of failing deep
    inside a render.

    Training hooks the harness calls (defaults do nothing):
        ``regularizer() -> Tensor | None`` added to the loss each step;
        ``on_step(step, total_steps) -> bool`` after each optimiser step, for pruning,
        subdivision, upsampling, occupancy updates; returns True when it replaced parameters,
        so the harness rebuilds the optimiser;
        ``param_groups(lr) -> list[dict]`` for per-tensor learning rates (a group may carry
        ``lr_final_ratio``, its own final / initial rate, instead of the run's);
        ``image_loss(pred, target) -> Tensor``, the photometric objective of integrators that
        train on whole images (``[H, W, 3]`` each, composited on white); default: MSE.
    """

    point_queries: bool = True

    def __init__(self, aabb: Tensor | list | None = None):
        super().__init__()
        if aabb is None:
            aabb = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]
        aabb = torch.as_tensor(aabb, dtype=torch.float32).reshape(2, 3)
        if not bool((aabb[1] > aabb[0]).all()):
            raise ValueError(
                f"aabb must be [[min xyz], [max xyz]] with max > min, got {aabb.tolist()}"
            )
        self.register_buffer("aabb", aabb)

    def density(self, x: Tensor) -> Tensor:
        raise NotImplementedError

    def forward(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        raise NotImplementedError

    def ray_bounds(self, rays: Rays, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        """``[near, far]`` (each ``[n_rays]``) tightened to where σ can be non-zero.

        Default: unchanged. Fields with a sparse occupied set (voxels, an occupancy grid)
        return tighter bounds; a ray that crosses nothing comes back with ``near == far``
        (zero weight). Integrators call this first, so samples go only where matter can be.
        """
        return near, far

    def occupied(self, x: Tensor) -> Tensor | None:
        """Bool ``[...]`` for points ``x`` ``[..., 3]``: False only where σ = 0 is guaranteed
        (the integrator then does not evaluate the field there), or None.

        Default: None, no point is known to be empty (every point is evaluated).
        """
        return None

    def regularizer(self) -> Tensor | None:
        return None

    def on_step(self, step: int, total_steps: int) -> bool:
        return False

    def param_groups(self, lr: float) -> list[dict]:
        return [{"params": [p for p in self.parameters() if p.requires_grad], "lr": lr}]

    def image_loss(self, pred: Tensor, target: Tensor) -> Tensor:
        return torch.mean((pred - target) ** 2)

    def normalize(self, x: Tensor) -> Tensor:
        """Map world points to [0, 1]^3 of the field's box."""
        return (x - self.aabb[0]) / (self.aabb[1] - self.aabb[0])


class RayOpticalDepth(ABC):
    """Exact optical depth along a fixed batch of rays, and its inverse.

    Built once per render by :meth:`ExactOpticalDepth.optical_depth_along` (a field may build
    per-ray structure here, e.g. grid crossings), then queried several times: at the ray ends,
    at the samples, and inverted. Subclasses implement :meth:`__call__`; :meth:`invert` is
    bisection on it unless a subclass has a closed form.
    """

    def __init__(self, rays: Rays):
        self.rays = rays

    @abstractmethod
    def __call__(self, t: Tensor) -> Tensor:
        """Λ(t) = ∫_0^t σ(o + s d) ds from each ray's origin, ``t`` ``[n_rays, n]`` →
        ``[n_rays, n]``, non-decreasing in ``t`` and differentiable in the field's
        parameters."""

    def density(self, t: Tensor) -> Tensor | None:
        """σ(t) = ∂Λ/∂t ``[n_rays, n]`` along the rays (no gradient), when this structure holds
        it in closed form; None (the default) when σ must come from the field itself. The
        opacity-inversion integrators need σ at their samples for the implicit-function
        gradient: a structure that answers here saves one density evaluation per sample."""
        return None

    def with_density(self, t: Tensor) -> tuple[Tensor, Tensor | None]:
        """``(self(t), self.density(t))``: what the implicit-function gradient needs at the
        samples; a structure may answer both from one lookup."""
        return self(t), self.density(t)

    def invert_with_density(
        self, tau: Tensor, near: Tensor, far: Tensor, lam_near: Tensor | None = None
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """``(t, Λ(t), σ(t))``: :meth:`invert`, then :meth:`with_density` at its result, what
        the implicit-function gradient needs. ``lam_near``: Λ(near) ``[n_rays]`` where the
        caller has it (as :meth:`__call__` gives it), for a structure that can skip computing
        it again; a structure may also reuse its inverse's lookups. Default: the two calls."""
        with torch.no_grad():
            t = self.invert(tau.detach(), near, far).detach()
        lam, sigma = self.with_density(t)
        return t, lam, sigma

    def invert(self, tau: Tensor, near: Tensor, far: Tensor) -> Tensor:
        """``t`` ``[n_rays, m]`` in ``[near, far]`` with Λ(t) - Λ(near) = τ (no gradient;
        the generalised inverse of :mod:`methods.numerics.bisection` on flat stretches).

        Args:
            tau: ``[n_rays, m]`` targets ≥ 0, measured from ``near``.
            near, far: ``[n_rays]``.

        Default: bisection on :meth:`__call__` (:func:`~methods.numerics.bisection.
        invert_bisection`, at its default tolerance).
        """
        with torch.no_grad():
            lam_near = self(near[:, None]).detach()

            def depth(t):
                return self(t) - lam_near

            t, _ = invert_bisection(depth, tau.detach(), near, far)
        return t


class ClosedFormRayOpticalDepth(RayOpticalDepth):
    """A :class:`RayOpticalDepth` for a field whose Λ is a function of ``(rays, t)`` with no
    per-ray structure: ``field.optical_depth(rays, t)``, inverted by
    ``field.invert_optical_depth(rays, tau, near, far)`` when ``closed_form_inverse`` else by
    bisection."""

    def __init__(self, field, rays: Rays, *, closed_form_inverse: bool = True):
        super().__init__(rays)
        self.field, self.closed_form_inverse = field, closed_form_inverse

    def __call__(self, t: Tensor) -> Tensor:
        return self.field.optical_depth(self.rays, t)

    def invert(self, tau: Tensor, near: Tensor, far: Tensor) -> Tensor:
        if not self.closed_form_inverse:
            return super().invert(tau, near, far)
        with torch.no_grad():
            return self.field.invert_optical_depth(self.rays, tau.detach(), near, far).detach()


@runtime_checkable
class ExactOpticalDepth(Protocol):
    """Capability: Λ along rays in closed form, and its inverse.

    ``optical_depth(rays, t) -> [n_rays, n]``: Λ(t) = ∫_0^t σ(o + s d) ds from each ray's
    origin, monotone in ``t`` and differentiable in the field's parameters;
    ``optical_depth_along(rays) -> RayOpticalDepth``: the same along fixed rays, built once for
    several queries, with ``invert(tau, near, far)``.

    Implemented by the grid fields (ours_grid, Plenoxels, DVGO with vertex densities), the
    Fourier-feature field and the 1D field. The opacity-inversion integrators use it for exact
    opacity when the field has it (``isinstance(field, ExactOpticalDepth)``).
    """

    def optical_depth(self, rays: Rays, t: Tensor) -> Tensor: ...

    def optical_depth_along(self, rays: Rays) -> RayOpticalDepth: ...


@dataclass
class Splats:
    """3D Gaussians as the ``splat`` integrator takes them, colour already evaluated for one
    camera centre.

    Attributes:
        means: ``[n, 3]`` world-space centres.
        covariances: ``[n, 3, 3]`` world-space covariances (symmetric positive definite).
        opacities: ``[n]`` peak opacity in (0, 1).
        colors: ``[n, 3]`` colour in [0, 1] seen from the camera centre.
    """

    means: Tensor
    covariances: Tensor
    opacities: Tensor
    colors: Tensor


@runtime_checkable
class SplatGaussians(Protocol):
    """Capability: the field is a set of 3D Gaussians the ``splat`` integrator rasterises.

    ``splats(camera_center [3]) -> Splats``: the Gaussians, with view-dependent colour
    evaluated for directions from ``camera_center``, differentiable in the field's parameters;
    ``observe_projection(means2d, radii, image_size)``: in training, the integrator hands back
    the screen-space centres ``[n, 2]`` (a tensor whose ``.grad`` holds the positional gradient
    after the backward pass), their pixel radii ``[n]`` (0: not drawn) and ``(W, H)``, the
    statistics adaptive density control needs.

    Implemented by the ``gaussians`` field (3D Gaussian splatting).
    """

    def splats(self, camera_center: Tensor) -> Splats: ...

    def observe_projection(self, means2d: Tensor, radii: Tensor, image_size) -> None: ...


@dataclass
class SplatParams:
    """The parameters behind :meth:`SplatGaussians.splats` of a 3D Gaussian splatting field,
    for a rasteriser that evaluates covariance and colour in its own kernels (the ``splat``
    integrator's ``numba`` backend): ``Σ = R S Sᵀ Rᵀ`` with ``R`` from the normalised
    quaternion, ``S = diag(exp log_scales)``; colour = clamp(SH(d) + 0.5, 0, 1) at degree
    ``sh_degree``, ``d`` the unit direction from the camera centre to the mean.

    Attributes:
        means: ``[n, 3]``; log_scales: ``[n, 3]``; quats: ``[n, 4]`` ``(w, x, y, z)``;
        opacities: ``[n]``; sh_dc: ``[n, 3, 1]``; sh_rest: ``[n, 3, K - 1]`` (at least the
        active degree's); sh_degree: the active SH degree.
    """

    means: Tensor
    log_scales: Tensor
    quats: Tensor
    opacities: Tensor
    sh_dc: Tensor
    sh_rest: Tensor
    sh_degree: int


@runtime_checkable
class SplatParameters(Protocol):
    """Optional, beside :class:`SplatGaussians`: ``splat_parameters() -> SplatParams``, the same
    Gaussians as ``splats`` gives, before covariance and colour are evaluated."""

    def splat_parameters(self) -> SplatParams: ...


POINT_QUERIES = "PointQueries"


def answers_point_queries(field) -> bool:
    """Whether ``field`` (an instance or a class) answers ``density(x)`` / ``forward(x, d)``."""
    return bool(getattr(field, "point_queries", True))


def has_capability(field, capability) -> bool:
    """``isinstance`` for a field instance, ``issubclass`` for a field class: the capability
    protocols are declared by the class (its methods), so both give the same answer."""
    return issubclass(field if isinstance(field, type) else type(field), capability)


def field_name(field) -> str:
    """The field's class name, for a field instance or a class."""
    return (field if isinstance(field, type) else type(field)).__name__


__all__ = [
    "POINT_QUERIES",
    "CapabilityError",
    "ClosedFormRayOpticalDepth",
    "ExactOpticalDepth",
    "Field",
    "RayOpticalDepth",
    "SplatGaussians",
    "SplatParameters",
    "SplatParams",
    "Splats",
    "answers_point_queries",
    "check_points",
    "field_name",
    "has_capability",
    "flat_points",
]
