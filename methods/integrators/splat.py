"""``splat``: the tile rasteriser of 3D Gaussian splatting (Kerbl et al. 2023), in torch ops.

A render is four pure steps, each a function here:

1. :func:`project_gaussians`: EWA splatting. Each Gaussian's centre goes through the pinhole
   projection; its covariance becomes ``Σ' = J W Σ Wᵀ Jᵀ`` with ``W`` the world → view rotation
   and ``J`` the projection's Jacobian at the centre (its ``x/z``, ``y/z`` clamped to 1.3 × the
   half field of view, as the paper's rasteriser does), plus a 0.3 px² low-pass dilation on the
   diagonal. Gaussians closer than ``near`` are culled. Its footprint is the 3σ ellipse
   ``dᵀ Σ'⁻¹ d ≤ 9``; the radius ``3 √λ_max`` bounds it.
2. :func:`bin_tiles`: every (tile, Gaussian) pair whose bounding square touches the tile, sorted
   by tile and, within a tile, by view depth of the centre (one global depth sort, then a stable
   sort by tile: the paper's combined key).
3. :func:`composite_tiles`: per tile, the pixels × the tile's depth-sorted Gaussians padded to
   the longest list, front to back: ``α = min(0.99, o · exp(-½ dᵀ Σ'⁻¹ d))``, skipped when
   ``α < 1/255`` or the pixel is outside the ellipse, and a pixel stops before the Gaussian
   that would take its transmittance below 1e-4 (that one and all behind are left out).
4. :class:`Splat` wires them: ``RenderOut`` with colour Σ wᵢ cᵢ (the harness composites white),
   opacity Σ wᵢ = 1 − T, depth Σ wᵢ tᵢ (``tᵢ`` the distance along the pixel's ray to the
   centre's depth plane) and, as evaluation counts, the (pixel, Gaussian) pairs composited.

Where this differs from the paper's CUDA rasteriser: a Gaussian contributes only inside its 3σ
ellipse (the paper's cut-off is the tile of its bounding square), which makes the image
independent of the tile size and lets a per-pixel loop over every Gaussian reproduce it exactly
(``tests/test_gaussians_splat.py``); the backward pass is autograd's (the gradient of the α
clamp at 0.99 is zero, the paper's kernel passes it through).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from nvsbench.methods.camera import Camera
from nvsbench.methods.fields.base import (
    CapabilityError,
    SplatGaussians,
    SplatParameters,
    Splats,
    has_capability,
)
from nvsbench.methods.integrators.base import ImageIntegrator, RenderOut

ALPHA_MAX = 0.99  # α clamp
ALPHA_MIN = 1.0 / 255.0  # smaller α is skipped
T_MIN = 1e-4  # a pixel stops before its transmittance would fall below this
DILATION = 0.3  # px², added to the screen-space covariance's diagonal (low-pass filter)
FOOTPRINT_SIGMAS = 3.0  # the footprint: the ellipse at this Mahalanobis distance
FRUSTUM_CLAMP = 1.3  # the Jacobian's x/z, y/z clamped to this × the half field of view
NEAR = 0.2  # view depth below which a Gaussian is culled
# Elements (pixels × padded Gaussians) of one compositing chunk: bounds peak memory.
CHUNK_ELEMENTS = 1 << 22
# Gaussians of a tile's list composited at a time; tiles whose pixels all stopped go no further.
SEGMENT = 64


@dataclass
class Projection:
    """Screen-space Gaussians (``n`` = all of the field's, culled ones with ``radius = 0``).

    Attributes:
        means2d: ``[n, 2]`` pixel coordinates (x right, y down; pixel centres at ``i + 0.5``).
        conics: ``[n, 3]`` the inverse 2D covariance ``(a, b, c)``: ``[[a, b], [b, c]]``.
        depths: ``[n]`` view depth of the centres.
        radii: ``[n]`` the 3σ radius in pixels (no gradient); 0 for culled Gaussians (the
            paper's radius: what density control counts as drawn and measures on screen).
        reach: ``[n]`` the radius binning uses: ``radii``, or less where ``α ≥ 1/255`` cannot
            hold that far (:func:`project_gaussians`' ``opacities``).
    """

    means2d: Tensor
    conics: Tensor
    depths: Tensor
    radii: Tensor
    reach: Tensor


def project_gaussians(
    means: Tensor,
    covariances: Tensor,
    camera: Camera,
    *,
    opacities: Tensor | None = None,
    near: float = NEAR,
    dilation: float = DILATION,
) -> Projection:
    """EWA projection of Gaussians ``means [n, 3]``, ``covariances [n, 3, 3]`` to ``camera``'s
    image (module docstring, step 1).

    With ``opacities [n]`` the radius also bounds where ``α ≥ 1/255`` can hold,
    ``o · exp(-½ r²/λ_max) ≥ 1/255``: ``r = √(2 ln(255 o) λ_max)`` when that is inside the 3σ
    ellipse (0 when ``o < 1/255``: never drawn). Only pixels the compositing skips anyway are
    left out, so the image is the same; the tile lists are shorter (faint Gaussians after an
    opacity reset have a third of the 3σ radius): :attr:`Projection.reach`."""
    rot, trans = camera.world_to_view(means.dtype)
    p = means @ rot.T + trans  # [n, 3] view space
    x, y, z = p.unbind(-1)
    visible = z > near
    zs = torch.where(visible, z, torch.ones_like(z))  # culled ones: finite, unused
    f = float(camera.focal)
    cx, cy = camera.principal_point
    means2d = torch.stack([f * x / zs + cx, f * y / zs + cy], -1)
    lim_x = FRUSTUM_CLAMP * 0.5 * camera.width / f
    lim_y = FRUSTUM_CLAMP * 0.5 * camera.height / f
    tx = (x / zs).clamp(-lim_x, lim_x)
    ty = (y / zs).clamp(-lim_y, lim_y)
    zero = torch.zeros_like(zs)
    jac = torch.stack(
        [
            torch.stack([f / zs, zero, -f * tx / zs], -1),
            torch.stack([zero, f / zs, -f * ty / zs], -1),
        ],
        -2,
    )  # [n, 2, 3]
    t = jac @ rot  # [n, 2, 3]
    cov2d = t @ covariances @ t.transpose(-1, -2)
    a = cov2d[:, 0, 0] + dilation
    b = cov2d[:, 0, 1]
    c = cov2d[:, 1, 1] + dilation
    det = a * c - b * b
    ok = visible & (det > 0)
    det_s = torch.where(ok, det, torch.ones_like(det))
    conics = torch.stack([c / det_s, -b / det_s, a / det_s], -1)
    with torch.no_grad():
        mid = 0.5 * (a + c)
        lam_max = mid + torch.sqrt((mid * mid - det).clamp_min(0.0))
        radii = torch.where(ok, FOOTPRINT_SIGMAS * lam_max.clamp_min(0.0).sqrt(), zero)
        # off screen: no pixel centre within the bounding square
        off = (
            (means2d[:, 0] + radii < 0)
            | (means2d[:, 0] - radii > camera.width)
            | (means2d[:, 1] + radii < 0)
            | (means2d[:, 1] - radii > camera.height)
        )
        radii = torch.where(off, zero, radii)
        reach = radii
        if opacities is not None:
            sigmas = 2.0 * torch.log((opacities.detach() / ALPHA_MIN).clamp_min(1.0))
            reach = torch.minimum(radii, sigmas.sqrt() * lam_max.clamp_min(0.0).sqrt())
    return Projection(means2d, conics, z, radii, reach)


@dataclass
class TileBins:
    """Per-tile lists of Gaussians, depth-sorted, padded: ``ids [n_tiles, k_max]`` with
    ``pad`` (= the number of Gaussians) in unused slots; ``counts [n_tiles]``."""

    ids: Tensor
    counts: Tensor
    pad: int
    tiles_x: int
    tiles_y: int
    tile: int


def bin_tiles(means2d: Tensor, radii: Tensor, depths: Tensor, width: int, height: int, tile: int):
    """Every (tile, Gaussian) pair whose bounding square ``centre ± radius`` touches the tile,
    sorted by tile then view depth (module docstring, step 2) → :class:`TileBins`."""
    if tile < 1:
        raise ValueError(f"tile must be >= 1 pixel, got {tile}")
    n = means2d.shape[0]
    tiles_x, tiles_y = math.ceil(width / tile), math.ceil(height / tile)
    n_tiles = tiles_x * tiles_y
    dev = means2d.device
    with torch.no_grad():
        order = torch.sort(depths.detach(), stable=True).indices  # front to back
        drawn = order[radii[order] > 0]
        mu, r = means2d.detach()[drawn], radii[drawn]
        x0, x1 = torch.floor((mu[:, 0] - r) / tile), torch.floor((mu[:, 0] + r) / tile)
        y0, y1 = torch.floor((mu[:, 1] - r) / tile), torch.floor((mu[:, 1] + r) / tile)
        on = (x1 >= 0) & (x0 < tiles_x) & (y1 >= 0) & (y0 < tiles_y)  # touches the image
        drawn, x0, x1, y0, y1 = drawn[on], x0[on], x1[on], y0[on], y1[on]
        x0, x1 = x0.clamp(0, tiles_x - 1).long(), x1.clamp(0, tiles_x - 1).long()
        y0, y1 = y0.clamp(0, tiles_y - 1).long(), y1.clamp(0, tiles_y - 1).long()
        nx, ny = x1 - x0 + 1, y1 - y0 + 1
        per = nx * ny
        g = torch.repeat_interleave(torch.arange(drawn.numel(), device=dev), per)
        start = torch.cumsum(per, 0) - per
        k = torch.arange(g.numel(), device=dev) - start[g]
        tile_id = (y0[g] + k // nx[g]) * tiles_x + x0[g] + k % nx[g]
        tile_id, perm = torch.sort(tile_id, stable=True)  # keeps the depth order in a tile
        gid = drawn[g[perm]]
        counts = torch.bincount(tile_id, minlength=n_tiles)
        k_max = int(counts.max()) if counts.numel() and gid.numel() else 0
        offsets = torch.cumsum(counts, 0) - counts
        slot = torch.arange(gid.numel(), device=dev) - offsets[tile_id]
        ids = torch.full((n_tiles, max(k_max, 1)), n, dtype=torch.long, device=dev)
        ids[tile_id, slot] = gid
    return TileBins(ids, counts, n, tiles_x, tiles_y, tile)


def pixel_centres(width: int, height: int, dtype=torch.float32, device=None) -> Tensor:
    """``[H * W, 2]`` pixel-centre coordinates ``(i + 0.5, j + 0.5)``, row-major."""
    j, i = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device) + 0.5,
        torch.arange(width, dtype=dtype, device=device) + 0.5,
        indexing="ij",
    )
    return torch.stack([i, j], -1).reshape(-1, 2)


def composite(
    pix: Tensor,
    means2d: Tensor,
    conics: Tensor,
    opacities: Tensor,
    colors: Tensor,
    depths: Tensor,
    t0: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Front-to-back compositing of pixels against depth-sorted Gaussian lists.

    Args:
        pix: ``[b, p, 2]`` pixel centres (``b`` groups, e.g. tiles, of ``p`` pixels).
        means2d, conics, opacities, colors, depths: ``[b, k, ...]`` each group's Gaussians in
            front-to-back order (padding: opacity 0).
        t0: ``[b, p]`` transmittance in front of these lists (a list continued from an
            earlier segment); None: 1.

    Returns:
        ``(rgb [b, p, 3], opacity [b, p], depth [b, p], pairs [b, p], t_end [b, p])``:
        Σ wᵢ cᵢ, Σ wᵢ, Σ wᵢ zᵢ (view depth; the caller turns it into ray distance), the number
        of Gaussians composited per pixel, and the product of ``t0`` and every ``1 − α`` of the
        list (below ``T_MIN`` once the pixel has stopped: it stays stopped in a next segment).
    """
    dx = pix[:, :, None, 0] - means2d[:, None, :, 0]  # [b, p, k]
    dy = pix[:, :, None, 1] - means2d[:, None, :, 1]
    half_a, b, half_c = (conics[:, None, :, i] * f for i, f in ((0, 0.5), (1, 1.0), (2, 0.5)))
    # q = ½ dᵀ Σ'⁻¹ d; α = o·exp(-q); inside the ellipse (q ≤ 4.5) and α ≥ 1/255 is one test
    # against the larger of the two per-Gaussian thresholds
    q = dx * (half_a * dx + b * dy) + half_c * dy * dy
    raw = opacities[:, None, :] * torch.exp(-q)
    with torch.no_grad():
        floor = torch.maximum(
            opacities * math.exp(-0.5 * FOOTPRINT_SIGMAS**2),
            torch.full_like(opacities, ALPHA_MIN),
        )
        take = (raw >= floor[:, None, :]).to(raw.dtype)
    alpha = raw.clamp_max(ALPHA_MAX) * take
    t_after = torch.cumprod(1.0 - alpha, -1)
    if t0 is not None:
        t_after = t0[..., None] * t_after
    first = torch.ones_like(t_after[..., :1]) if t0 is None else t0[..., None]
    t_before = torch.cat([first, t_after[..., :-1]], -1)
    # a pixel stops before the Gaussian that would take T below T_MIN: a prefix of its list
    with torch.no_grad():
        live = (t_after >= T_MIN).to(raw.dtype)
    w = alpha * t_before * live
    rgb = torch.einsum("bpk,bkc->bpc", w, colors)
    depth = torch.einsum("bpk,bk->bp", w, depths)
    with torch.no_grad():
        pairs = (w > 0).sum(-1)
    return rgb, w.sum(-1), depth, pairs, t_after[..., -1]


def composite_tiles(
    proj: Projection,
    opacities: Tensor,
    colors: Tensor,
    bins: TileBins,
    width: int,
    height: int,
    chunk_elements: int = CHUNK_ELEMENTS,
    segment: int = SEGMENT,
) -> tuple[Tensor, Tensor, Tensor, int]:
    """Every tile's pixels against its list (module docstring, step 3) → ``(rgb [H*W, 3],
    opacity [H*W], z-depth [H*W], pairs composited)``.

    Tiles go longest list first, in chunks of at most ``chunk_elements`` pixel × Gaussian
    entries, each chunk padded only to its own longest list; a chunk's lists are composited
    ``segment`` Gaussians at a time, and a tile whose every pixel has stopped (T < 1e-4) is
    dropped from the later segments (the early termination, vectorised; the same image).
    """
    tile = bins.tile
    dtype, dev = proj.means2d.dtype, proj.means2d.device
    pad1 = lambda x, v: torch.cat([x, x.new_full((1, *x.shape[1:]), v)])  # noqa: E731
    mu, con = pad1(proj.means2d, 0.0), pad1(proj.conics, 0.0)
    opa, col, dep = pad1(opacities, 0.0), pad1(colors, 0.0), pad1(proj.depths, 0.0)
    # the tiles' pixel coordinates, [n_tiles, tile², 2]
    local = pixel_centres(tile, tile, dtype, dev)
    ty, tx = torch.meshgrid(
        torch.arange(bins.tiles_y, device=dev),
        torch.arange(bins.tiles_x, device=dev),
        indexing="ij",
    )
    origin = torch.stack([tx, ty], -1).reshape(-1, 1, 2).to(dtype) * tile
    pix = origin + local[None]
    order = torch.sort(bins.counts, descending=True, stable=True).indices.tolist()
    counts = bins.counts.tolist()
    parts, done = [], []
    s = 0
    p = tile * tile
    while s < len(order):
        k = max(counts[order[s]], 1)
        e = s + max(1, chunk_elements // (p * min(k, segment)))
        sel = torch.tensor(order[s:e], device=dev)
        b = sel.numel()
        rgb = torch.zeros(b, p, 3, dtype=dtype, device=dev)
        opacity, depth = torch.zeros(b, p, dtype=dtype, device=dev), torch.zeros_like(rgb[..., 0])
        pairs = torch.zeros(b, p, dtype=torch.long, device=dev)
        t = torch.ones(b, p, dtype=dtype, device=dev)
        live = torch.arange(b, device=dev)
        for g0 in range(0, k, segment):
            ids = bins.ids[sel[live], g0 : g0 + segment]
            r, o, d, n, t_end = composite(
                pix[sel[live]], mu[ids], con[ids], opa[ids], col[ids], dep[ids], t[live]
            )
            rgb, opacity = rgb.index_add(0, live, r), opacity.index_add(0, live, o)
            depth, pairs = depth.index_add(0, live, d), pairs.index_add(0, live, n)
            t = t.index_copy(0, live, t_end)
            live = live[(t_end.detach() >= T_MIN).any(-1)]
            if live.numel() == 0:
                break
        parts.append((rgb, opacity, depth, pairs))
        done.append(sel)
        s = e
    rgb, opacity, depth, pairs = (torch.cat(x) for x in zip(*parts, strict=True))
    # [tiles in chunk order, tile², ...] → the image, row-major; pixels beyond it dropped
    pix_i = pix[torch.cat(done)].reshape(-1, 2).floor().long()
    keep = (pix_i[:, 0] < width) & (pix_i[:, 1] < height)
    sel = keep.nonzero(as_tuple=True)[0]
    sel = sel[(pix_i[sel, 1] * width + pix_i[sel, 0]).argsort()]
    return (
        rgb.reshape(-1, 3)[sel],
        opacity.reshape(-1)[sel],
        depth.reshape(-1)[sel],
        int(pairs.reshape(-1)[sel].sum()),
    )


def ray_distance_scale(camera: Camera, dtype=torch.float32, device=None) -> Tensor:
    """``[H * W]`` length of each pixel's view-space direction with unit depth: a point at view
    depth ``z`` on the pixel's ray is at distance ``z ·`` this from the camera."""
    pix = pixel_centres(camera.width, camera.height, dtype, device)
    cx, cy = camera.principal_point
    u = (pix[:, 0] - cx) / camera.focal
    v = (pix[:, 1] - cy) / camera.focal
    return torch.sqrt(1.0 + u * u + v * v)


# Rasterisers: the compiled CPU one (methods/integrators/splat_numba.py, the default), this
# module's (the reference) and the gsplat package's CUDA one.
BACKENDS = ("numba", "torch", "gsplat")


class Splat(ImageIntegrator):
    """The 3D Gaussian splatting rasteriser (module docstring). Needs a field with
    :class:`~methods.fields.base.SplatGaussians`.

    Args:
        tile: tile side in pixels (the paper's 16).
        near: view depth below which Gaussians are culled.
        dilation: px² added to the screen-space covariance (the paper's 0.3).
        backend: ``numba`` (the same rasteriser compiled for the CPU,
            :mod:`methods.integrators.splat_numba`), ``torch`` (this module, the reference) or
            ``gsplat`` (its CUDA rasteriser, :mod:`methods.integrators.splat_gsplat`; where CUDA
            and the package are present).
    """

    name = "splat"

    def __init__(
        self,
        tile: int = 16,
        near: float = NEAR,
        dilation: float = DILATION,
        backend: str = "numba",
    ):
        if backend not in BACKENDS:
            raise ValueError(
                f"splat: backend must be one of {', '.join(BACKENDS)}, got {backend!r}"
            )
        if backend == "numba":
            from nvsbench.methods.integrators.splat_numba import numba_missing

            why = numba_missing()
            if why is not None:
                raise ValueError(why)
        if tile < 1:
            raise ValueError(f"splat: tile must be >= 1 pixel, got {tile}")
        if not near > 0:
            raise ValueError(f"splat: near must be > 0, got {near}")
        if not dilation >= 0:
            raise ValueError(f"splat: dilation must be >= 0, got {dilation}")
        self.tile, self.near, self.dilation = int(tile), float(near), float(dilation)
        self.backend = backend

    def missing_capabilities(self, field) -> list[str]:
        return [] if has_capability(field, SplatGaussians) else [SplatGaussians.__name__]

    def prepare(self) -> float:
        """Compile (or load from the disk cache) the ``numba`` backend's kernels now, before a
        training clock starts; returns the seconds (0 for the other backends)."""
        if self.backend != "numba":
            return 0.0
        from nvsbench.methods.integrators.splat_numba import warm_up

        return warm_up()

    def render_image(self, field, camera: Camera, *, train: bool, generator=None) -> RenderOut:
        if not has_capability(field, SplatGaussians):
            raise CapabilityError(
                field, self.name, "SplatGaussians (a set of 3D Gaussians to rasterise)"
            )
        g: Splats = self._splats(field, camera)
        cam = Camera(camera.c2w.to(g.means), camera.focal, camera.width, camera.height)
        if self.backend != "torch":
            return self._render_compiled(field, g, cam, train)
        proj = project_gaussians(
            g.means,
            g.covariances,
            cam,
            opacities=g.opacities,
            near=self.near,
            dilation=self.dilation,
        )
        if train and proj.means2d.requires_grad:
            proj.means2d.retain_grad()
            field.observe_projection(proj.means2d, proj.radii, (cam.width, cam.height))
        bins = bin_tiles(proj.means2d, proj.reach, proj.depths, cam.width, cam.height, self.tile)
        rgb, opacity, z, pairs = composite_tiles(
            proj, g.opacities, g.colors, bins, cam.width, cam.height
        )
        depth = z * ray_distance_scale(cam, z.dtype, z.device)
        n = cam.width * cam.height
        return RenderOut(
            rgb=rgb,
            opacity=opacity,
            depth=depth,
            density_evals=pairs,
            color_evals=pairs,
            n_rays=n,
            extras={"n_gaussians": int(g.means.shape[0]), "drawn": int((proj.radii > 0).sum())},
        )

    def _splats(self, field, camera: Camera) -> Splats:
        """The field's Gaussians for ``camera``; the ``numba`` backend evaluates covariance and
        colour in its own kernels where the field gives its raw parameters."""
        if self.backend == "numba" and has_capability(field, SplatParameters):
            from nvsbench.methods.integrators.splat_numba import gaussians_splats

            p = field.splat_parameters()
            if p.means.device.type == "cpu":
                return gaussians_splats(p, camera.center)
        return field.splats(camera.center)

    def _render_compiled(self, field, g: Splats, cam: Camera, train: bool) -> RenderOut:
        """The ``numba`` or ``gsplat`` backend: the same outputs from their kernels."""
        if self.backend == "numba":
            from nvsbench.methods.integrators.splat_numba import rasterize

            rgb, opacity, z, means2d, radii, evals = rasterize(
                g, cam, tile=self.tile, near=self.near, dilation=self.dilation
            )
        else:
            from nvsbench.methods.integrators.splat_gsplat import rasterize

            rgb, opacity, z, means2d, radii, evals = rasterize(
                g, cam, near=self.near, dilation=self.dilation
            )
        if train and means2d.requires_grad:
            means2d.retain_grad()
            field.observe_projection(means2d, radii, (cam.width, cam.height))
        depth = z * ray_distance_scale(cam, z.dtype, z.device)
        return RenderOut(
            rgb=rgb,
            opacity=opacity,
            depth=depth,
            density_evals=evals,
            color_evals=evals,
            n_rays=cam.width * cam.height,
            extras={"n_gaussians": int(g.means.shape[0]), "drawn": int((radii > 0).sum())},
        )


__all__ = [
    "ALPHA_MAX",
    "BACKENDS",
    "ALPHA_MIN",
    "DILATION",
    "T_MIN",
    "Projection",
    "Splat",
    "TileBins",
    "bin_tiles",
    "composite",
    "composite_tiles",
    "pixel_centres",
    "project_gaussians",
    "ray_distance_scale",
]
