"""3D Gaussian splatting (Kerbl, Kopanas, Leimkühler, Drettakis, SIGGRAPH 2023): the scene as a
set of anisotropic 3D Gaussians, drawn by the ``splat`` integrator.

Each Gaussian has a mean, a scale (stored as its log), a rotation (a quaternion, normalised when
used), an opacity (stored as its logit) and view-dependent colour as real SH coefficients up to
degree 3 (colour = SH(d) + 0.5, clamped to [0, 1]; ``d`` from the camera centre to the mean).
Its covariance is ``Σ = R S Sᵀ Rᵀ``.

As the paper does for synthetic scenes:

* **Initialisation**: ``n_init`` points uniformly at random in the scene box, colour ≈ grey
  (DC = U(0, 1)/255), isotropic scale = the root mean squared distance to the 3 nearest
  neighbours, identity rotation, opacity 0.1.
* **Loss** (:meth:`GaussianField.image_loss`): ``(1 − λ) L1 + λ (1 − SSIM)``, λ = 0.2, on whole
  images composited on white.
* **Learning rates** (:meth:`GaussianField.param_groups`): per parameter, the position's
  ``lr × spatial_lr_scale`` decayed exponentially to ``lr_final × spatial_lr_scale`` (the run's
  ``optim.lr`` / ``optim.lr_final``), the others constant; Adam with β = (0.9, 0.999).
* **SH degree**: starts at 0, one more every ``sh_every`` of training, up to ``sh_degree``.
* **Adaptive density control** (:meth:`GaussianField.on_step`): the mean norm of the screen-space
  positional gradient (in NDC units, the paper's) of each Gaussian over the views it was drawn
  in; every ``densify_every`` from ``densify_from`` to ``densify_until`` of training, those above
  ``grad_threshold`` are cloned (max scale ≤ ``percent_dense × spatial_lr_scale``) or split into
  two samples of themselves with scales / 1.6; then Gaussians with opacity < ``min_opacity``
  are pruned, and after the first opacity reset also those wider than ``max_screen_radius`` px
  on screen or ``0.1 × spatial_lr_scale`` in world space. Every ``opacity_reset_every`` (and
  at ``densify_from``, for white backgrounds) opacities are clamped to ≤ 0.01. Schedules are
  fractions of the training budget (``fields/schedule.py``), the paper's 30k-step ones scaled.
* **Adam state** across replacements: kept for surviving Gaussians, zero for new ones and for
  a reset opacity (:meth:`GaussianField.optimizer_carry`, which the training loop applies).

**As a density field** (quadrature, hierarchical and the ``ours_*`` integrators;
``methods/fields/gaussian_density.py``'s maths): σ(x) = Σ_i σ_i g(q_i(x)), each Gaussian
truncated at 3σ, with peak density σ_i = −log(1 − α_i) / (√(2π) s̄_i) from its opacity α_i
(≤ 0.99) and the geometric mean s̄_i of its scales: a ray through the centre of an isotropic
Gaussian then has the splat's opacity α_i (an anisotropic one: 1 − (1 − α_i)^(s/s̄), s its
extent along the ray). Colour at a point is the σ-weighted mean of the Gaussians' SH colours
along the ray's direction. The same parameters train through either path, and a model trained
through one renders through the other. Ray training has no screen-space gradient: density
control then uses the world-space positional gradient norm of the Gaussians a step touched
(``grad_threshold_world``), and prunes by opacity and world size only.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from nvsbench.methods.encodings.sh import sh_basis, sh_dim
from nvsbench.methods.fields.base import Field, SplatParams, Splats, flat_points
from nvsbench.methods.fields.gaussian_density import (
    GaussianParams,
    GaussianRayOpticalDepth,
    optical_depth,
    point_density,
    point_radiance,
)
from nvsbench.methods.numerics.ssim import ssim
from nvsbench.methods.rays import Rays

INIT_OPACITY = 0.1
RESET_OPACITY = 0.01
SPLIT_SAMPLES = 2
SPLIT_SCALE = 0.8 * SPLIT_SAMPLES  # a split's children have scale / 1.6
KNN_CHUNK = 1024  # rows per distance block in the nearest-neighbour scale initialisation
ADAM_BETAS = (0.9, 0.999)
# The density field's peak density from the opacity (GaussianField.density_params): the splat's
# clamp on α, and √(2π) (a Gaussian's line integral through its centre is √(2π) s σ_peak).
ALPHA_MAX = 0.99
SQRT_2PI = math.sqrt(2.0 * math.pi)


def quaternion_to_matrix(q: Tensor) -> Tensor:
    """Rotation matrices ``[n, 3, 3]`` from quaternions ``[n, 4]`` ``(w, x, y, z)`` (normalised
    here)."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        -1,
    ).reshape(-1, 3, 3)


def covariance(log_scales: Tensor, quats: Tensor) -> Tensor:
    """``Σ = R S Sᵀ Rᵀ`` ``[n, 3, 3]`` from log-scales ``[n, 3]`` and quaternions ``[n, 4]``."""
    m = quaternion_to_matrix(quats) * torch.exp(log_scales)[:, None, :]
    return m @ m.transpose(-1, -2)


def _knn_brute(queries: Tensor, points: Tensor, k: int) -> Tensor:
    """Mean squared distance of each query to its ``k`` nearest ``points`` (itself excluded:
    the queries are among the points)."""
    out = []
    for s in range(0, queries.shape[0], KNN_CHUNK):
        d2 = torch.cdist(queries[s : s + KNN_CHUNK], points).square()
        out.append(torch.topk(d2, k + 1, largest=False).values[:, 1:].mean(-1))
    return torch.cat(out) if out else queries.new_zeros(0)


def knn_scale(points: Tensor, k: int = 3) -> Tensor:
    """``[n]`` root mean squared distance of each point to its ``k`` nearest others (n > k).

    Exact, through a voxel grid (about 2 points a cell): candidates from the 27 cells around
    each point; points whose ``k``-th candidate is farther than a cell (so a nearer point may
    lie outside the 27) are answered by brute force.
    """
    n = points.shape[0]
    if n <= 4 * KNN_CHUNK:
        return _knn_brute(points, points, k).clamp_min(1e-7).sqrt()
    lo = points.min(0).values
    extent = (points.max(0).values - lo).clamp_min(1e-9)
    h = float((extent.prod() * 2.0 / n) ** (1.0 / 3.0))
    dims = ((extent / h).floor().long() + 1).tolist()
    cell = ((points - lo) / h).floor().long()
    cid = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    cid_sorted, order = torch.sort(cid, stable=True)
    pts = points[order]
    counts = torch.bincount(cid_sorted, minlength=dims[0] * dims[1] * dims[2])
    starts = torch.cumsum(counts, 0) - counts
    m = int(counts.max())
    offs = torch.tensor(
        [[a, b, c] for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)], dtype=torch.long
    )
    grid = torch.tensor(dims)
    nb = cell[order][:, None, :] + offs[None]  # [n, 27, 3] neighbour cells
    ok = ((nb >= 0) & (nb < grid)).all(-1)
    nid = torch.where(ok, (nb[..., 0] * dims[1] + nb[..., 1]) * dims[2] + nb[..., 2], 0)
    cnt = torch.where(ok, counts[nid], 0)
    j = torch.arange(m)
    has = cnt[..., None] > j  # [n, 27, m]
    idx = torch.where(has, starts[nid][..., None] + j, 0).reshape(n, -1)
    d2 = (pts[idx] - pts[:, None, :]).square().sum(-1)
    d2 = torch.where(has.reshape(n, -1), d2, math.inf)
    best = torch.topk(d2, k + 1, dim=1, largest=False).values
    mean = best[:, 1:].mean(-1)  # best[:, 0] is the point itself (distance 0)
    far = ~(best[:, k] <= h * h)
    if bool(far.any()):
        mean[far] = _knn_brute(pts[far], pts, k)
    out = torch.empty_like(mean)
    out[order] = mean
    return out.clamp_min(1e-7).sqrt()


def image_loss(pred: Tensor, target: Tensor, lambda_dssim: float) -> Tensor:
    """``(1 − λ) · L1 + λ · (1 − SSIM)`` of ``[H, W, 3]`` images."""
    l1 = torch.mean(torch.abs(pred - target))
    return (1.0 - lambda_dssim) * l1 + lambda_dssim * (1.0 - ssim(pred, target))


def every_steps(fraction: float, total_steps: int) -> int:
    """A period given as a fraction of training → steps (≥ 1)."""
    return max(1, round(float(fraction) * total_steps))


class GaussianField(Field):
    """A set of 3D Gaussians (module docstring). Capabilities: ``SplatGaussians``, point
    queries (``density``, ``forward``) and ``ExactOpticalDepth``.

    Args:
        aabb: the scene box (initial points are drawn in it).
        n_init: initial Gaussians.
        sh_degree: the highest SH degree (0-3); ``sh_every``: fraction of training between
            degree increments.
        spatial_lr_scale: the scene extent the position lr and the size thresholds scale with
            (the paper's camera extent: 1.1 × the cameras' distance from their centre).
        lr_sh, lr_sh_rest, lr_opacity, lr_scale, lr_rotation: constant learning rates.
        lambda_dssim: weight of the D-SSIM term.
        densify_from, densify_until, densify_every, opacity_reset_every: fractions of training.
        grad_threshold: mean screen-space gradient norm (NDC) above which a Gaussian densifies.
        grad_threshold_world: the same for ray training, on the world-space gradient of the
            mean (there is no screen).
        percent_dense: clone / split boundary, a fraction of ``spatial_lr_scale``.
        min_opacity: prune below; ``max_screen_radius``: pixels; ``max_gaussians``: no
            densification beyond this count (None: no cap).
    """

    def __init__(
        self,
        aabb=None,
        *,
        n_init: int = 2000,
        sh_degree: int = 3,
        sh_every: float = 1 / 30,
        spatial_lr_scale: float = 3.5,
        lr_sh: float = 2.5e-3,
        lr_sh_rest: float = 2.5e-3 / 20,
        lr_opacity: float = 0.05,
        lr_scale: float = 5e-3,
        lr_rotation: float = 1e-3,
        lambda_dssim: float = 0.2,
        densify_from: float = 500 / 30000,
        densify_until: float = 0.5,
        densify_every: float = 100 / 30000,
        opacity_reset_every: float = 0.1,
        grad_threshold: float = 2e-4,
        grad_threshold_world: float = 1e-4,
        percent_dense: float = 0.01,
        min_opacity: float = 0.005,
        max_screen_radius: float = 20.0,
        max_gaussians: int | None = None,
    ):
        super().__init__(aabb)
        sh_dim(sh_degree)  # validates
        if n_init < 4:
            raise ValueError(f"n_init must be >= 4 (3 neighbours set the scales), got {n_init}")
        if not 0.0 <= lambda_dssim <= 1.0:
            raise ValueError(f"lambda_dssim must be in [0, 1], got {lambda_dssim}")
        for name, f in (
            ("densify_from", densify_from),
            ("densify_until", densify_until),
            ("densify_every", densify_every),
            ("opacity_reset_every", opacity_reset_every),
            ("sh_every", sh_every),
        ):
            if not 0.0 <= float(f) <= 1.0:
                raise ValueError(f"{name} is a fraction of training in [0, 1], got {f}")
        self.sh_degree, self.sh_every = int(sh_degree), float(sh_every)
        self.active_sh_degree = 0
        self.spatial_lr_scale = float(spatial_lr_scale)
        self.lrs = {
            "sh_dc": lr_sh,
            "sh_rest": lr_sh_rest,
            "opacity_logits": lr_opacity,
            "log_scales": lr_scale,
            "quats": lr_rotation,
        }
        self.lambda_dssim = float(lambda_dssim)
        self.densify_from, self.densify_until = float(densify_from), float(densify_until)
        self.densify_every, self.opacity_reset_every = float(densify_every), opacity_reset_every
        self.grad_threshold, self.percent_dense = float(grad_threshold), float(percent_dense)
        self.grad_threshold_world = float(grad_threshold_world)
        self.min_opacity, self.max_screen_radius = float(min_opacity), float(max_screen_radius)
        self.max_gaussians = None if max_gaussians is None else int(max_gaussians)

        lo, hi = self.aabb[0], self.aabb[1]
        means = lo + (hi - lo) * torch.rand(n_init, 3)
        dc = torch.rand(n_init, 3, 1) / 255.0
        self.means = nn.Parameter(means)
        self.log_scales = nn.Parameter(torch.log(knn_scale(means))[:, None].repeat(1, 3))
        self.quats = nn.Parameter(torch.tensor([1.0, 0.0, 0.0, 0.0]).repeat(n_init, 1))
        self.opacity_logits = nn.Parameter(
            torch.full((n_init,), math.log(INIT_OPACITY / (1 - INIT_OPACITY)))
        )
        self.sh_dc = nn.Parameter(dc)
        self.sh_rest = nn.Parameter(torch.zeros(n_init, 3, sh_dim(sh_degree) - 1))
        self._reset_stats()
        self._observed = None  # (means2d, radii, (W, H)) of the last training render
        self._carry: list | None = None
        self._along_cache = None  # (key tensors, their versions, grad mode, Λ along rays)
        self.resets_done = 0

    # --- the Gaussians ---

    @property
    def n_gaussians(self) -> int:
        return self.means.shape[0]

    @property
    def opacities(self) -> Tensor:
        return torch.sigmoid(self.opacity_logits)

    def covariances(self) -> Tensor:
        return covariance(self.log_scales, self.quats)

    def colors(self, camera_center: Tensor) -> Tensor:
        """``[n, 3]`` colour of each Gaussian seen from ``camera_center`` ``[3]`` (at the active
        SH degree)."""
        k = sh_dim(self.active_sh_degree)
        coeffs = torch.cat([self.sh_dc, self.sh_rest], -1)[..., :k]
        d = self.means - camera_center.to(self.means)
        d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        rgb = (coeffs * sh_basis(d, self.active_sh_degree)[:, None, :]).sum(-1) + 0.5
        return rgb.clamp(0.0, 1.0)

    def splats(self, camera_center: Tensor) -> Splats:
        return Splats(self.means, self.covariances(), self.opacities, self.colors(camera_center))

    def splat_parameters(self) -> SplatParams:
        return SplatParams(
            self.means,
            self.log_scales,
            self.quats,
            self.opacities,
            self.sh_dc,
            self.sh_rest,
            self.active_sh_degree,
        )

    def observe_projection(self, means2d: Tensor, radii: Tensor, image_size) -> None:
        self._observed = (means2d, radii.detach(), tuple(int(v) for v in image_size))

    # --- ray integrators: Gaussians as a density field (methods/fields/gaussian_density.py) ---

    def density_params(self) -> GaussianParams:
        """The Gaussians as a density field (module docstring): peak density
        σ_i = −log(1 − α_i) / (√(2π) s̄_i), α_i the opacity (≤ ALPHA_MAX) and s̄_i the geometric
        mean of the scales, differentiable in every parameter."""
        scales = torch.exp(self.log_scales)
        alpha = self.opacities.clamp_max(ALPHA_MAX)
        mean_scale = torch.exp(self.log_scales.mean(-1))
        peak = -torch.log1p(-alpha) / (SQRT_2PI * mean_scale)
        sh = torch.cat([self.sh_dc, self.sh_rest], -1).transpose(1, 2)  # [N, K, 3]
        rotations = quaternion_to_matrix(self.quats)
        return GaussianParams(self.means, rotations, scales, peak, sh, self.active_sh_degree)

    def density(self, x: Tensor) -> Tensor:
        flat = flat_points(x, "GaussianField.density: x")
        return point_density(self.density_params(), flat).reshape(x.shape[:-1])

    def forward(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        flat = flat_points(x, "GaussianField: x")
        sigma, rgb = point_radiance(self.density_params(), flat, d.reshape(-1, 3))
        return sigma.reshape(x.shape[:-1]), rgb.reshape(*x.shape[:-1], 3)

    def __getstate__(self):
        """Copies and pickles leave the pair-search cache behind (it holds an autograd graph,
        which ``copy.deepcopy`` refuses, and belongs to one render)."""
        state = dict(super().__getstate__())
        state["_along_cache"] = None
        return state

    def _along(self, rays: Rays, *, take: bool) -> GaussianRayOpticalDepth:
        """Λ along ``rays``, its (ray, Gaussian) pairs found once for a render's
        ``ray_bounds`` and its ``optical_depth_along``: kept while the rays (the same tensors),
        the parameters (the same tensors, unchanged) and the grad mode stay; ``take`` hands it
        out and forgets it (a differentiable graph is used once)."""
        key = (rays.origins, rays.directions, *self.parameters())
        versions = tuple(t._version for t in key)
        grad = torch.is_grad_enabled()
        c = self._along_cache
        if (
            c is not None
            and len(c[0]) == len(key)
            and all(a is b for a, b in zip(c[0], key, strict=True))
            and c[1] == versions
            and c[2] == grad
        ):
            along = c[3]
        else:
            along = GaussianRayOpticalDepth(self.density_params(), rays)
        self._along_cache = None if take else (key, versions, grad, along)
        return along

    def ray_bounds(self, rays: Rays, near: Tensor, far: Tensor) -> tuple[Tensor, Tensor]:
        """``[near, far]`` tightened to the union of the k-σ supports each ray meets."""
        return self._along(rays, take=False).bounds(near, far)

    def optical_depth(self, rays: Rays, t: Tensor) -> Tensor:
        return optical_depth(self.density_params(), rays, t)

    def optical_depth_along(self, rays: Rays) -> GaussianRayOpticalDepth:
        return self._along(rays, take=True)

    # --- training hooks ---

    def image_loss(self, pred: Tensor, target: Tensor) -> Tensor:
        return image_loss(pred, target, self.lambda_dssim)

    def param_groups(self, lr: float) -> list[dict]:
        groups = [
            {
                "params": [self.means],
                "lr": lr * self.spatial_lr_scale,
                "name": "means",
                "betas": ADAM_BETAS,
            }
        ]
        for name, rate in self.lrs.items():
            p = getattr(self, name)
            if p.numel() == 0 and name == "sh_rest":
                continue
            groups.append(
                {
                    "params": [p],
                    "lr": rate,
                    "lr_final_ratio": 1.0,
                    "name": name,
                    "betas": ADAM_BETAS,
                }
            )
        return groups

    def _reset_stats(self) -> None:
        n = self.means.shape[0]
        self.grad_accum = torch.zeros(n, device=self.means.device)
        self.grad_count = torch.zeros(n, device=self.means.device)
        self.max_radii = torch.zeros(n, device=self.means.device)
        self.world_stats = False  # statistics from ray batches (world-space gradients)

    def _accumulate(self) -> None:
        """Add the last training render's screen-space gradient norms to the statistics (a ray
        integrator's step: the world-space ones, :meth:`_accumulate_world`)."""
        if self._observed is None:
            self._accumulate_world()
            return
        means2d, radii, (w, h) = self._observed
        self._observed = None
        grad = means2d.grad
        if grad is None or grad.shape[0] != self.n_gaussians:
            return
        with torch.no_grad():
            ndc = grad * grad.new_tensor([0.5 * w, 0.5 * h])  # d pixel / d ndc = size / 2
            drawn = radii > 0
            self.grad_accum[drawn] += ndc[drawn].norm(dim=-1)
            self.grad_count[drawn] += 1
            self.max_radii[drawn] = torch.maximum(self.max_radii[drawn], radii[drawn])

    @torch.no_grad()
    def _accumulate_world(self) -> None:
        """A ray integrator's step: each Gaussian the step's loss touched adds the norm of its
        mean's gradient (world units) to the statistics."""
        grad = self.means.grad
        if grad is None or grad.shape[0] != self.n_gaussians:
            return
        norm = grad.norm(dim=-1)
        touched = norm > 0
        self.grad_accum[touched] += norm[touched]
        self.grad_count[touched] += 1
        self.world_stats = True

    def on_step(self, step: int, total_steps: int) -> bool:
        self._accumulate()
        it = step + 1  # the paper counts iterations from 1
        if (
            self.active_sh_degree < self.sh_degree
            and it % every_steps(self.sh_every, total_steps) == 0
        ):
            self.active_sh_degree += 1
        start = every_steps(self.densify_from, total_steps)
        until = round(self.densify_until * total_steps)
        changed = False
        if start < it < until and it % every_steps(self.densify_every, total_steps) == 0:
            self.densify_and_prune(prune_large=self.resets_done > 0)
            changed = True
        if it < until and (
            it % every_steps(self.opacity_reset_every, total_steps) == 0 or it == start
        ):
            self.reset_opacity()
            changed = True
        return changed

    # --- adaptive density control ---

    def _replace(self, new: dict[str, Tensor], src: Tensor) -> None:
        """Replace every per-Gaussian parameter by ``new[name]``; new row ``i`` continues old row
        ``src[i]`` (-1: a new Gaussian), which is what the optimiser state follows."""
        carry = self._carry or []
        for name, value in new.items():
            old = getattr(self, name)
            p = nn.Parameter(value.detach().contiguous())
            setattr(self, name, p)
            # a parameter replaced twice since the optimiser last saw it: compose the maps
            prev = next((k for k, (_, n, _) in enumerate(carry) if n is old), None)
            if prev is None:
                carry.append((old, p, src))
            else:
                first, _, prev_src = carry[prev]
                composed = torch.where(src >= 0, prev_src[src.clamp_min(0)], -1)
                carry[prev] = (first, p, composed)
        self._carry = carry

    def optimizer_carry(self) -> list[tuple[Tensor, Tensor, Tensor | None]]:
        """``(old parameter, new parameter, src)`` for each parameter replaced since the last
        call: new row ``i`` takes the optimiser state of old row ``src[i]``, zero state where
        ``src[i] = -1``; cleared by the call."""
        out, self._carry = self._carry or [], None
        return out

    def _params(self) -> dict[str, Tensor]:
        return {n: getattr(self, n).detach() for n in ("means", *self.lrs)}

    @torch.no_grad()
    def densify_and_prune(self, *, prune_large: bool) -> None:
        """Clone, split, then prune (module docstring); resets the gradient statistics."""
        n = self.n_gaussians
        grads = torch.nan_to_num(self.grad_accum / self.grad_count, nan=0.0)
        big = torch.exp(self.log_scales).amax(-1) > self.percent_dense * self.spatial_lr_scale
        hot = grads >= (self.grad_threshold_world if self.world_stats else self.grad_threshold)
        if self.max_gaussians is not None and n >= self.max_gaussians:
            hot = torch.zeros_like(hot)
        clone, split = hot & ~big, hot & big
        p = self._params()
        src = torch.arange(n, device=self.means.device)
        # clones: exact copies (new optimiser state)
        p = {k: torch.cat([v, v[clone]]) for k, v in p.items()}
        src = torch.cat([src, torch.full((int(clone.sum()),), -1, device=src.device)])
        split = torch.cat([split, torch.zeros(int(clone.sum()), dtype=torch.bool)])
        # splits: SPLIT_SAMPLES samples of each, smaller; the originals go
        ns = int(split.sum())
        if ns:
            scales = torch.exp(p["log_scales"][split]).repeat(SPLIT_SAMPLES, 1)
            rots = quaternion_to_matrix(p["quats"][split]).repeat(SPLIT_SAMPLES, 1, 1)
            offsets = (rots @ torch.normal(torch.zeros_like(scales), scales)[..., None])[..., 0]
            child = {k: v[split].repeat(SPLIT_SAMPLES, *([1] * (v.ndim - 1))) for k, v in p.items()}
            child["means"] = child["means"] + offsets
            child["log_scales"] = torch.log(scales / SPLIT_SCALE)
            keep = ~split
            p = {k: torch.cat([v[keep], child[k]]) for k, v in p.items()}
            src = torch.cat([src[keep], torch.full((SPLIT_SAMPLES * ns,), -1, device=src.device)])
        # prune: transparent, and (after an opacity reset) too large on screen or in the world
        prune = torch.sigmoid(p["opacity_logits"]) < self.min_opacity
        if prune_large:
            radii = torch.where(src >= 0, self.max_radii[src.clamp_min(0)], 0.0)
            too_big = torch.exp(p["log_scales"]).amax(-1) > 0.1 * self.spatial_lr_scale
            prune = prune | (radii > self.max_screen_radius) | too_big
        keep = ~prune
        self._replace({k: v[keep] for k, v in p.items()}, src[keep])
        self._reset_stats()

    @torch.no_grad()
    def reset_opacity(self) -> None:
        """Opacities clamped to ≤ 0.01 (their optimiser state restarts)."""
        logit = math.log(RESET_OPACITY / (1 - RESET_OPACITY))
        value = torch.minimum(self.opacity_logits, torch.full_like(self.opacity_logits, logit))
        src = torch.full((self.n_gaussians,), -1, device=self.means.device)
        self._replace({"opacity_logits": value}, src)
        self.resets_done += 1


__all__ = ["GaussianField", "covariance", "image_loss", "knn_scale", "quaternion_to_matrix"]
