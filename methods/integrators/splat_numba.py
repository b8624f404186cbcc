"""The ``splat`` integrator's compiled CPU backend (``integrator.backend=numba``, the default).

The torch route's rasteriser (:mod:`methods.integrators.splat`: the same projection, binning,
compositing and their rules, to float rounding) as numba kernels
(:mod:`methods.integrators.splat_kernels`), wrapped as two autograd Functions so the field and
the loss stay torch:

* :class:`ProjectFunction`: means, covariances → means2d, conics, depths (and the radii and
  reach, without gradient). means2d is an output of its own, so density control reads its
  ``.grad`` as on the torch route (``retain_grad``).
* :class:`RasterizeFunction`: the projected Gaussians, opacities, colours → colour, opacity
  and view depth per pixel; binning happens in its forward, and its backward is the paper's
  (per pixel the final transmittance and the last Gaussian kept; back to front; one gradient
  row per (tile, Gaussian) pair, summed after in a fixed order: deterministic at any thread
  count).

Threads: the kernels run on as many threads as torch has (``torch.get_num_threads()``, which
the harness sets from the cell's ``threads``), one pool at a time: numba's ``workqueue``
layer (its own pthreads, which sleep between kernels) rather than ``omp``, which would load
a second OpenMP runtime beside torch's and keep two spinning pools (docs/design.md §10).
Compilation: cached on disk (numba's ``cache=True``); :func:`warm_up` compiles or loads every
kernel on a tiny problem, which the training loop times apart from ``train_s`` (``compile_s``).
"""

from __future__ import annotations

import importlib.util
import math
import os
import time

import numpy as np
import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from nvsbench.methods.camera import Camera
from nvsbench.methods.fields.base import SplatParams, Splats

THREADING_LAYER = "workqueue"
_kernels = None


def numba_missing() -> str | None:
    """None when the backend can run here, else the one-line fix."""
    if importlib.util.find_spec("numba") is None:
        return (
            "integrator.backend=numba needs the numba package (pip install 'numba>=0.59'), "
            "or choose integrator.backend=torch"
        )
    return None


def kernels():
    """The kernels module, imported once (with the threading layer chosen first)."""
    global _kernels
    if _kernels is None:
        why = numba_missing()
        if why is not None:
            raise RuntimeError(why)
        import numba

        if "NUMBA_THREADING_LAYER" not in os.environ:
            numba.config.THREADING_LAYER = THREADING_LAYER
        from nvsbench.methods.integrators import splat_gaussian_kernels, splat_kernels

        _kernels = (splat_kernels, splat_gaussian_kernels)
    return _kernels[0]


def gaussian_kernels():
    """The covariance and colour kernels' module (:func:`kernels` first)."""
    kernels()
    return _kernels[1]


def numba_threads() -> int:
    """The size of numba's pool (the most threads its kernels can run on)."""
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def set_threads() -> int:
    """numba's kernels on torch's thread count (at most numba's pool); returns it."""
    kernels()  # the threading layer is chosen before numba starts its threads
    import numba

    n = max(1, min(torch.get_num_threads(), numba_threads()))
    if numba.get_num_threads() != n:
        numba.set_num_threads(n)
    return n


def _np(x: Tensor) -> np.ndarray:
    return x.detach().contiguous().numpy()


def _camera_args(cam: Camera, dtype: torch.dtype, near: float, dilation: float) -> dict:
    rot, trans = cam.world_to_view(dtype)
    nd = _np(torch.zeros((), dtype=dtype)).dtype.type
    cx, cy = cam.principal_point
    f = float(cam.focal)
    lim = np.array([1.3 * 0.5 * cam.width / f, 1.3 * 0.5 * cam.height / f], dtype=nd)
    return {
        "rot": np.ascontiguousarray(_np(rot.cpu())),
        "trans": np.ascontiguousarray(_np(trans.cpu())),
        "f": nd(f),
        "cx": nd(cx),
        "cy": nd(cy),
        "near": nd(near),
        "dil": nd(dilation),
        "lim": lim,
        "rules": kernels().rules(nd),
        "width": int(cam.width),
        "height": int(cam.height),
    }


class GaussiansFunction(torch.autograd.Function):
    """``(means, log_scales, quats, sh_dc, sh_rest, degree, camera centre)`` → ``(covariances
    [n, 3, 3], colours [n, 3])``: the field's covariance and SH colour, compiled
    (:mod:`methods.integrators.splat_gaussian_kernels`)."""

    @staticmethod
    def forward(ctx, means, log_scales, quats, sh_dc, sh_rest, degree: int, center):
        arrays = [_np(t) for t in (means, log_scales, quats, sh_dc, sh_rest)]
        ctx.arrays, ctx.degree, ctx.center = arrays, int(degree), center
        covs, colors = gaussian_kernels().forward(*arrays, int(degree), center)
        return torch.from_numpy(covs), torch.from_numpy(colors)

    @staticmethod
    @once_differentiable
    def backward(ctx, g_cov, g_col):
        means = ctx.arrays[0]
        n = means.shape[0]
        z = lambda g, shape: _np(g) if g is not None else np.zeros(shape, means.dtype)  # noqa: E731
        grads = gaussian_kernels().backward(
            *ctx.arrays, ctx.degree, ctx.center, z(g_cov, (n, 3, 3)), z(g_col, (n, 3))
        )
        return (*(torch.from_numpy(g) for g in grads), None, None)


def gaussians_splats(p: SplatParams, camera_center: Tensor) -> Splats:
    """:class:`~methods.fields.base.Splats` from the raw parameters, covariance and colour by
    :class:`GaussiansFunction` (the field's ``splats`` to float rounding)."""
    center = _np(camera_center.to(p.means.dtype).cpu()).copy()
    covs, colors = GaussiansFunction.apply(
        p.means, p.log_scales, p.quats, p.sh_dc, p.sh_rest, p.sh_degree, center
    )
    return Splats(p.means, covs, p.opacities, colors)


class ProjectFunction(torch.autograd.Function):
    """``(means [n, 3], covariances [n, 3, 3], opacities [n] (read, no gradient), camera
    arguments)`` → ``(means2d, conics, depths, radii, reach)`` (the torch route's
    :class:`~methods.integrators.splat.Projection`)."""

    @staticmethod
    def forward(ctx, means, covs, opacities, cam: dict):
        k = kernels()
        c = cam
        out = k.project_forward(
            _np(means), _np(covs), _np(opacities), c["rot"], c["trans"], c["f"], c["cx"],
            c["cy"], c["width"], c["height"], c["near"], c["dil"], c["lim"], c["rules"],
        )  # fmt: skip
        m2, con, dep, radii, reach = (torch.from_numpy(a) for a in out)
        ctx.save_for_backward(means, covs)
        ctx.cam = cam
        ctx.mark_non_differentiable(radii, reach)
        return m2, con, dep, radii, reach

    @staticmethod
    @once_differentiable
    def backward(ctx, g_m2, g_con, g_dep, _radii, _reach):
        means, covs = ctx.saved_tensors
        c = ctx.cam
        z = lambda g, shape: _np(g) if g is not None else np.zeros(shape, _np(means).dtype)  # noqa: E731
        n = means.shape[0]
        d_means, d_covs = kernels().project_backward(
            _np(means), _np(covs), c["rot"], c["trans"], c["f"], c["near"], c["dil"], c["lim"],
            z(g_m2, (n, 2)), z(g_con, (n, 3)), z(g_dep, (n,)),
        )  # fmt: skip
        return torch.from_numpy(d_means), torch.from_numpy(d_covs), None, None


_scratch: dict = {}


def scratch_rows(pairs: int, dtype) -> np.ndarray:
    """``[pairs, ROW]`` rows for the backward's per-pair gradients, from one buffer per dtype
    that is kept and grown (a backward uses it only until it returns): a fresh array of
    megabytes each step costs its page faults again, about a third of the step."""
    k = kernels()
    buf = _scratch.get(np.dtype(dtype))
    if buf is None or buf.shape[0] < pairs:
        buf = np.empty((max(pairs, 1024) * 5 // 4, k.ROW), dtype)
        _scratch[np.dtype(dtype)] = buf
    return buf[:pairs]


class RasterizeFunction(torch.autograd.Function):
    """``(means2d, conics, depths, opacities, colours, reach, geometry)`` → ``(rgb [H*W, 3],
    opacity [H*W], view depth [H*W])``; the composited (pixel, Gaussian) pairs are left on
    ``geometry["pairs"]`` (an int)."""

    @staticmethod
    def forward(ctx, means2d, conics, depths, opacities, colors, reach, geo: dict):
        k = kernels()
        m2, con, dep = _np(means2d), _np(conics), _np(depths)
        tile = geo["tile"]
        tile_off, ids, pair_off, pair_of = k.bin_tiles(
            m2, _np(reach), dep, m2.dtype.type(tile), geo["tiles_x"], geo["tiles_y"]
        )
        pg = k.pack_gaussians(m2, con, _np(opacities), _np(colors), dep)
        rgb, opa, z, t_end, last, pairs = k.composite_forward(
            pg, ids, tile_off, geo["xs"], geo["ys"], tile, geo["tiles_x"], geo["width"],
            geo["height"], geo["rules"],
        )  # fmt: skip
        geo["pairs"] = int(pairs.sum())
        ctx.geo = geo
        ctx.state = (pg, ids, tile_off, pair_off, pair_of, t_end, last)
        ctx.n = means2d.shape[0]
        out = torch.from_numpy(rgb), torch.from_numpy(opa), torch.from_numpy(z)
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, g_rgb, g_opa, g_dep):
        pg, ids, tile_off, pair_off, pair_of, t_end, last = ctx.state
        geo = ctx.geo
        n_pix = geo["width"] * geo["height"]
        z = lambda g, shape: _np(g) if g is not None else np.zeros(shape, pg.dtype)  # noqa: E731
        k = kernels()
        rows = scratch_rows(ids.shape[0], pg.dtype)
        k.composite_backward(
            pg, ids, tile_off, geo["xs"], geo["ys"], geo["tile"], geo["tiles_x"], geo["width"],
            geo["height"], geo["rules"], t_end, last, z(g_rgb, (n_pix, 3)), z(g_opa, (n_pix,)),
            z(g_dep, (n_pix,)), rows,
        )  # fmt: skip
        per = torch.from_numpy(k.reduce_pairs(rows, pair_off, pair_of))
        return per[:, 0:2], per[:, 2:5], per[:, 9], per[:, 5], per[:, 6:9], None, None


def _geometry(cam: Camera, tile: int, nd) -> dict:
    """The image's tiling and pixel-centre coordinates (``nd``: the numpy float type)."""
    nd = np.dtype(nd)
    w, h = int(cam.width), int(cam.height)
    return {
        "tile": int(tile),
        "tiles_x": math.ceil(w / tile),
        "tiles_y": math.ceil(h / tile),
        "width": w,
        "height": h,
        "xs": np.arange(w, dtype=nd) + nd.type(0.5),
        "ys": np.arange(h, dtype=nd) + nd.type(0.5),
        "rules": kernels().rules(nd),
    }


def rasterize(g: Splats, cam: Camera, *, tile: int, near: float, dilation: float):
    """``(rgb [H*W, 3] premultiplied, opacity [H*W], view depth [H*W], means2d [n, 2] (an
    output whose ``.grad`` density control reads), radii [n] (0: not drawn), pairs
    composited)``, the torch route's quantities from the compiled kernels."""
    if g.means.device.type != "cpu":
        raise ValueError(
            f"integrator.backend=numba rasterises on the CPU, the Gaussians are on "
            f"{g.means.device}: choose integrator.backend=gsplat or torch there"
        )
    set_threads()
    dtype = g.means.dtype
    cam_args = _camera_args(cam, dtype, near, dilation)
    m2, con, dep, radii, reach = ProjectFunction.apply(
        g.means, g.covariances, g.opacities.detach(), cam_args
    )
    geo = _geometry(cam, tile, cam_args["f"].dtype)
    rgb, opacity, z = RasterizeFunction.apply(m2, con, dep, g.opacities, g.colors, reach, geo)
    return rgb, opacity, z, m2, radii, geo["pairs"]


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel, float32, on a tiny scene, forward
    and backward; returns the seconds it took."""
    t0 = time.perf_counter()
    gen = torch.Generator().manual_seed(0)
    n = 8
    p = SplatParams(
        (0.4 * (torch.rand(n, 3, generator=gen) - 0.5)).requires_grad_(),
        torch.full((n, 3), -2.5, requires_grad=True),
        torch.randn(n, 4, generator=gen).requires_grad_(),
        torch.full((n,), 0.5, requires_grad=True),
        torch.randn(n, 3, 1, generator=gen).requires_grad_(),
        torch.randn(n, 3, 15, generator=gen).requires_grad_(),
        3,
    )
    c2w = torch.eye(4)
    c2w[:3, 3] = torch.tensor([0.0, 0.0, 2.0])  # looking down -z at the origin
    cam = Camera(c2w, 10.0, 6, 5)
    g = gaussians_splats(p, cam.center)
    rgb, opacity, z, *_ = rasterize(g, cam, tile=4, near=0.2, dilation=0.3)
    (rgb.sum() + opacity.sum() + z.sum()).backward()
    return time.perf_counter() - t0


__all__ = [
    "THREADING_LAYER",
    "GaussiansFunction",
    "ProjectFunction",
    "RasterizeFunction",
    "gaussian_kernels",
    "gaussians_splats",
    "kernels",
    "numba_missing",
    "numba_threads",
    "rasterize",
    "set_threads",
    "warm_up",
]
