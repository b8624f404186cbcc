"""The evaluation protocol: render held-out views, save them, and score the saved files.

Renders are composited on white, clamped to [0, 1] and quantised to uint8 exactly as written to
PNG; metrics are computed from the PNGs read back from disk (so anyone recomputing them from the
files gets the recorded numbers). Rays that miss the scene box are background and are not
rendered.

An integrator that draws whole images (``renders_images``) renders each view from its camera
instead, every pixel; its evaluation counts are per pixel. Any subset of rays (the anytime
curve's pixels) is drawn by rendering the views they come from and taking their pixels.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from nvsbench.bench.cell.data import WHITE, RayBatch, composite_render
from nvsbench.bench.stats import geometry, lpips
from nvsbench.bench.stats.metrics import PROTOCOL, UINT8_MAX, image_metrics, psnr, quantize_uint8
from nvsbench.scenes.blender import sha256_file

# Rays per integrator call at evaluation: bounds peak memory (n_rays × n_samples × width).
DEFAULT_CHUNK_RAYS = 4096


@dataclass
class RenderedImages:
    rgb: np.ndarray  # [n_images, H, W, 3] float in [0, 1], composited on white
    depth: np.ndarray  # [n_images, H, W]
    opacity: np.ndarray  # [n_images, H, W]
    seconds_per_image: float
    density_evals_per_ray: float
    color_evals_per_ray: float


@torch.no_grad()
def render_batch(field, integrator, data: RayBatch, chunk_rays: int = DEFAULT_CHUNK_RAYS):
    """Render every ray of ``data`` deterministically (``train=False``), in chunks.

    Returns ``(rgb [n, 3] on white, opacity [n], depth [n], density_evals, color_evals)``;
    evaluation counts are totals over the rays that hit the box (for an integrator that draws
    whole images: over every pixel of the views rendered).
    """
    if getattr(integrator, "renders_images", False):
        return render_pixels(field, integrator, data)
    n = len(data)
    device = data.near.device
    rgb = torch.full((n, 3), WHITE, device=device)
    opacity = torch.zeros(n, device=device)
    depth = torch.zeros(n, device=device)
    hit = (data.far > data.near).nonzero(as_tuple=True)[0]
    dens = col = 0
    for start in range(0, hit.numel(), chunk_rays):
        idx = hit[start : start + chunk_rays]
        part = data.index(idx)
        out = integrator.render(field, part.rays, part.near, part.far, train=False, generator=None)
        rgb[idx] = composite_render(out.rgb, out.opacity)
        opacity[idx] = out.opacity
        depth[idx] = out.depth
        dens += out.density_evals
        col += out.color_evals
    return rgb, opacity, depth, dens, col


@torch.no_grad()
def render_view(field, integrator, data: RayBatch, k: int):
    """View ``k`` of ``data`` drawn whole from its camera (``train=False``) → ``(rgb [H*W, 3] on
    white, opacity, depth, density_evals, color_evals)``."""
    out = integrator.render_image(field, data.camera(k), train=False, generator=None)
    rgb = composite_render(out.rgb, out.opacity)
    return rgb, out.opacity, out.depth, out.density_evals, out.color_evals


@torch.no_grad()
def render_pixels(field, integrator, data: RayBatch):
    """The rays of ``data`` by an integrator that draws whole images: each view they come from
    rendered once, its pixels taken (``data.pixels``) → :func:`render_batch`'s tuple."""
    if data.pixels is None or data.cameras is None:
        raise ValueError(
            f"integrator {integrator.name!r} draws whole images: the rays must carry their "
            "cameras and pixels (bench.cell.data.rays_from_images)"
        )
    _, h, w = data.image_shape
    n = len(data)
    rgb = torch.empty(n, 3, device=data.near.device)
    opacity, depth = torch.empty(n, device=rgb.device), torch.empty(n, device=rgb.device)
    dens = col = 0
    view = torch.div(data.pixels, h * w, rounding_mode="floor")
    for k in torch.unique(view).tolist():
        sel = (view == k).nonzero(as_tuple=True)[0]
        pix = data.pixels[sel] - k * h * w
        v_rgb, v_op, v_dep, d, c = render_view(field, integrator, data, k)
        rgb[sel], opacity[sel], depth[sel] = v_rgb[pix], v_op[pix], v_dep[pix]
        dens += d
        col += c
    return rgb, opacity, depth, dens, col


def render_images(field, integrator, data: RayBatch, chunk_rays: int = DEFAULT_CHUNK_RAYS):
    """Render all images of ``data`` (a split's rays); timed per image."""
    n_img, h, w = data.image_shape
    field.eval()
    rgbs, depths, ops = [], [], []
    dens = col = 0
    images = getattr(integrator, "renders_images", False)
    n_hit = n_img * h * w if images else int((data.far > data.near).sum())
    t0 = time.perf_counter()
    for k in range(n_img):
        if images:
            rgb, op, dep, d, c = render_view(field, integrator, data, k)
        else:
            rgb, op, dep, d, c = render_batch(field, integrator, data.image(k), chunk_rays)
        rgbs.append(rgb.reshape(h, w, 3).cpu().numpy())
        ops.append(op.reshape(h, w).cpu().numpy())
        depths.append(dep.reshape(h, w).cpu().numpy())
        dens += d
        col += c
    seconds = (time.perf_counter() - t0) / max(n_img, 1)
    return RenderedImages(
        np.clip(np.stack(rgbs), 0.0, 1.0),
        np.stack(depths),
        np.stack(ops),
        seconds,
        dens / max(n_hit, 1),
        col / max(n_hit, 1),
    )


def save_png(img: np.ndarray, path: Path) -> None:
    Image.fromarray(quantize_uint8(img)).save(path)


def read_png(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"))


def evaluate_views(
    field,
    integrator,
    data: RayBatch,
    out_dir: Path,
    chunk_rays: int = DEFAULT_CHUNK_RAYS,
    truth: geometry.GeometryTruth | None = None,
) -> dict:
    """Render, save and score every view of ``data`` under ``out_dir``.

    Writes ``render_XXX.png`` and ``gt_XXX.png`` (the white-composited ground truth, quantised the
    same way), and returns the metrics computed from the files read back, with their sha256.
    The geometry figures (bench/stats/geometry.py) come from the rendered depth and opacity against
    ``truth`` (None: mask-based figures only), their arrays saved beside the PNGs; their
    seconds are ``geometry_s``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rendered = render_images(field, integrator, data, chunk_rays)
    n_img, h, w = data.image_shape
    gt = data.rgb.reshape(n_img, h, w, 3).cpu().numpy()
    per_view, hashes = [], {}
    for k in range(n_img):
        pred_path, gt_path = out_dir / f"render_{k:03d}.png", out_dir / f"gt_{k:03d}.png"
        save_png(rendered.rgb[k], pred_path)
        save_png(gt[k], gt_path)
        per_view.append(image_metrics(read_png(pred_path), read_png(gt_path)))
        hashes[pred_path.name] = sha256_file(pred_path)
        hashes[gt_path.name] = sha256_file(gt_path)
    metrics = _mean_metrics(per_view)
    metrics.update(add_lpips(per_view, out_dir))
    t_geometry = time.perf_counter()
    geo, geo_files = geometry.score_rendered(out_dir, rendered.depth, rendered.opacity, data, truth)
    for m, g in zip(per_view, geo, strict=True):
        m.update(g)
    metrics.update(geometry.summary(geo, truth))
    hashes.update(geo_files)
    geometry_s = time.perf_counter() - t_geometry
    metrics["per_view"] = per_view
    return {
        "metrics": metrics,
        "render_s_per_image": rendered.seconds_per_image,
        "density_evals_per_ray": rendered.density_evals_per_ray,
        "color_evals_per_ray": rendered.color_evals_per_ray,
        "files": hashes,
        "protocol": {**PROTOCOL, "geometry": geometry.PROTOCOL},
        "geometry_s": geometry_s,
    }


def _mean_metrics(per_view: list[dict]) -> dict:
    keys = per_view[0].keys() if per_view else []
    return {k: float(np.mean([m[k] for m in per_view])) for k in keys}


def add_lpips(per_view: list[dict], out_dir: Path) -> dict:
    """Score each view's saved ``render_XXX.png`` against ``gt_XXX.png`` with LPIPS (into its
    ``per_view`` entry) where the weights are on disk; return ``{"lpips": mean, "lpips_net":
    backbone, "lpips_weights": {sha256 of both weight files}}``, or ``{"lpips": None,
    "lpips_reason": why}`` (weights missing, images too small)."""
    model, reason = lpips.load_lpips()
    values = []
    if model is not None:
        try:
            for k in range(len(per_view)):
                pred = read_png(Path(out_dir) / f"render_{k:03d}.png")
                values.append(
                    lpips.lpips_uint8(model, pred, read_png(Path(out_dir) / f"gt_{k:03d}.png"))
                )
        except ValueError as e:
            model, reason = None, str(e)
    if model is None or not values:
        return {"lpips": None, "lpips_reason": reason or "no views"}
    for m, v in zip(per_view, values, strict=True):
        m["lpips"] = v
    return {"lpips": float(np.mean(values)), "lpips_net": model.net, "lpips_weights": model.weights}


def recompute_metrics(out_dir: Path) -> dict:
    """Mean metrics recomputed from the saved ``render_*.png`` / ``gt_*.png`` pairs (LPIPS too,
    as :func:`add_lpips` records it)."""
    out_dir = Path(out_dir)
    preds = sorted(out_dir.glob("render_*.png"))
    if not preds:
        raise FileNotFoundError(f"no render_*.png in {out_dir}")
    per_view = [
        image_metrics(read_png(p), read_png(out_dir / p.name.replace("render_", "gt_")))
        for p in preds
    ]
    means = _mean_metrics(per_view)
    if [p.name for p in preds] == [f"render_{k:03d}.png" for k in range(len(preds))]:
        means["lpips"] = add_lpips(per_view, out_dir)["lpips"]
    return means


# --- Anytime curves: PSNR on a fixed held-out pixel set while training ---

# Seeds the choice of curve pixels. Fixed, not the cell's seed, so every cell of a scene is
# scored on the same pixels and curves of different cells compare pixel for pixel.
CURVE_PIXEL_SEED = 0


def checkpoint_steps(steps: int, points: int) -> list[int]:
    """About ``points`` step counts spaced geometrically in ``[1, steps]``, ``steps`` included.

    Rounding merges the smallest ones, so fewer come back for short runs; ``points = 0`` gives
    none (no curve). A checkpoint ``s`` is taken after ``s`` optimiser steps.
    """
    if points <= 0:
        return []
    if points == 1:
        return [steps]
    grid = np.round(np.geomspace(1, steps, min(points, steps))).astype(int)
    return sorted(set(grid.tolist()) | {steps})


def curve_pixels(data: RayBatch, n_pixels: int) -> RayBatch:
    """A fixed random set of ``n_pixels`` pixels (rays) of ``data``'s views, drawn uniformly over
    all their pixels (background included, as the full-view protocol scores them)."""
    gen = torch.Generator().manual_seed(CURVE_PIXEL_SEED)
    n = len(data)
    idx = torch.randperm(n, generator=gen)[: min(n_pixels, n)].sort().values
    return data.index(idx)


@torch.no_grad()
def pixel_psnr(field, integrator, data: RayBatch, chunk_rays: int = DEFAULT_CHUNK_RAYS) -> float:
    """PSNR of the rays of ``data`` rendered deterministically, under the protocol's rule
    (white background, clamped, quantised to uint8); ``data`` is any set of pixels ``[n]``."""
    was_training = field.training
    field.eval()
    rgb = render_batch(field, integrator, data, chunk_rays)[0]
    field.train(was_training)
    if not bool(torch.isfinite(rgb).all()):
        # a diverging run: NaN on the curve, and the training loop's guard reports the failure
        return float("nan")
    pred = quantize_uint8(rgb.cpu().numpy()).astype(np.float64) / UINT8_MAX
    gt = quantize_uint8(data.rgb.cpu().numpy()).astype(np.float64) / UINT8_MAX
    return psnr(pred[None], gt[None])
