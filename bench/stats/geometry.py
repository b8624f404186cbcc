"""Geometry metrics from the exact ground truth: depth, opacity, floaters and surface error.

The generated scenes know their geometry exactly (a depth map per view, the mesh itself), so
each test view is scored on it beside its colour, under :data:`PROTOCOL` (written into every
record's ``protocol.geometry``):

- **depth** ``D̂``: the rendered depth normalised by the rendered opacity, ``Σ wᵢtᵢ / Σ wᵢ``
  (``t`` the distance along the unit ray), converted to the dataset's convention, the distance
  along the camera's −Z axis: ``z = t · (d · (−z_cam))`` for the unit ray direction ``d``;
  ``0`` where nothing is rendered (``Σ wᵢ = 0``), the dataset's "no hit".
- **depth error**: mean ``|D̂ − D|`` over the pixels whose ground-truth alpha is ≥ 0.5 and
  whose ground truth has a depth (``D > 0``: a pixel covered at its edge can have its centre
  ray miss), and the share of them within :data:`DEPTH_TOLERANCE` of the scene's size (the
  scene box's diagonal).
- **opacity error**: mean ``|Ô − α|`` over all pixels.
- **floaters**: mean ``Ô`` over the pixels whose ground-truth alpha is 0.
- **surface error**: the view's predicted points (``D̂`` back-projected where ``Ô ≥ 0.5``)
  against the mesh: accuracy, their mean distance to the mesh (trimesh's closest point);
  completeness, the mean distance of the visible mesh (the ground-truth depth back-projected
  where ``α ≥ 0.5``) to the predicted points (a k-d tree). The points queried are subsampled
  evenly in pixel order (deterministic): at most :data:`ACCURACY_POINTS` predicted points per
  view (the mesh queries are the cost) and :data:`COMPLETENESS_POINTS` visible ones.

Pure functions on arrays: every field and integrator is scored by the same calls from its
rendered depth and opacity (bench/cell/evaluate.py). A figure that cannot be computed is ``None``:
no depth files (a Blender folder from elsewhere), no mesh, or no pixel of the kind it averages
over; the reason goes beside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

# Ground-truth alpha at or above this is the object (depth error; completeness points); the
# rendered opacity at or above it makes a predicted surface point.
SURFACE_ALPHA = 0.5
# Depth within this fraction of the scene's size (the scene box's diagonal) counts as right.
DEPTH_TOLERANCE = 0.01
# Surface error: at most this many points per view are queried (even stride in pixel order).
# trimesh's closest-point queries dominate the geometry's cost (1024 a view took 12 % of a 64 px
# dvgo x quadrature cell's evaluation, 256 two thirds of the geometry's time in a 32 px plenoxels
# x quadrature one); the k-d tree's are cheap.
ACCURACY_POINTS = 128
COMPLETENESS_POINTS = 1024

PER_VIEW_KEYS = (
    "depth_error",
    "depth_within",
    "opacity_error",
    "floaters",
    "surface_accuracy",
    "surface_completeness",
)

PROTOCOL = {
    "name": "nvsbench-geometry-v1",
    "depth": "rendered depth normalised by rendered opacity, sum(w*t)/sum(w) with t the distance "
    "along the unit ray, converted to the dataset's convention (distance along the camera's -Z "
    "axis, scene units): z = t * dot(d, -z_cam); 0 where sum(w) = 0",
    "depth_error": "mean |D_pred - D_gt| over pixels with ground-truth alpha >= 0.5 and a "
    "ground-truth depth (D_gt > 0: its centre ray hits)",
    "depth_within": f"share of those pixels with |D_pred - D_gt| <= {DEPTH_TOLERANCE} x scene "
    "size (the scene box's diagonal, dataset.aabb)",
    "opacity_error": "mean |O_pred - alpha| over all pixels",
    "floaters": "mean O_pred over pixels with ground-truth alpha = 0",
    "surface_accuracy": "mean distance from the predicted points (D_pred back-projected where "
    "O_pred >= 0.5) to the dataset's mesh (trimesh.proximity.closest_point)",
    "surface_completeness": "mean distance from the visible mesh (ground-truth depth "
    "back-projected where alpha >= 0.5) to the nearest predicted point (scipy cKDTree); "
    "infinite distance is not used: a view with no predicted point records null",
    "subsampling": f"at most {ACCURACY_POINTS} predicted points (accuracy) and "
    f"{COMPLETENESS_POINTS} visible points (completeness) per view, every k-th in row-major "
    "pixel order (k = ceil(n / max)), deterministic; completeness queries all predicted points",
    "summary": "each metric's mean over the test views that have it (per view in per_view)",
    "files": "render_XXX_depth.npy (D_pred), render_XXX_opacity.npy (O_pred), gt_XXX_depth.npy "
    "(the dataset's test depth), gt_XXX_alpha.npy (float32 [H, W]) beside the PNGs",
}


NO_TRUTH_REASON = "no ground-truth geometry given"


@dataclass
class GeometryTruth:
    """What a split's test views know about their geometry.

    Attributes:
        depth: ``[n, H, W]`` float32 ground-truth depth (along −Z, 0 = no hit), or None.
        mesh: the scene's mesh (``trimesh.Trimesh``) in the cameras' world frame, or None.
        scale: the scene's size, the scene box's diagonal (scene units).
        reason: why depth (and so the depth-based figures) is missing, else None.
        mesh_reason: why the mesh (and so the surface error) is missing, else None.
    """

    depth: np.ndarray | None
    mesh: object | None
    scale: float
    reason: str | None = None
    mesh_reason: str | None = None


def known(truth: GeometryTruth | None) -> GeometryTruth:
    """``truth``, or for None the truth of a split that knows only its alpha."""
    if truth is None:
        return GeometryTruth(None, None, float("nan"), NO_TRUTH_REASON, NO_TRUTH_REASON)
    return truth


def scene_scale(aabb) -> float:
    """The scene's size: the diagonal of its box ``[2, 3]``."""
    aabb = np.asarray(aabb, dtype=np.float64)
    return float(np.linalg.norm(aabb[1] - aabb[0]))


def truth_from_dataset(dataset, n_test: int) -> GeometryTruth:
    """The first ``n_test`` test views' depth and the mesh of a loaded Blender dataset; each
    None with its reason where the folder does not ship it."""
    from nvsbench.scenes.blender import DEPTH_SUFFIX, MESH_FILE

    test = dataset.split("test")
    depth, reason = None, None
    if test.depths is None:
        reason = f"no test depth files (test/*{DEPTH_SUFFIX}) in the dataset"
    else:
        depth = np.asarray(test.depths[:n_test], dtype=np.float32)
    mesh, mesh_reason = None, None
    path = Path(dataset.root) / MESH_FILE
    if depth is None:
        mesh_reason = reason
    elif not path.is_file():
        mesh_reason = f"no {MESH_FILE} in the dataset"
    else:
        import trimesh

        mesh = trimesh.load(path, force="mesh", process=False)
        mesh.triangles_tree  # noqa: B018  built once here (loading), not in each evaluation
    return GeometryTruth(depth, mesh, scene_scale(dataset.aabb), reason, mesh_reason)


def ray_cosines(directions: np.ndarray, c2w: np.ndarray) -> np.ndarray:
    """``[H, W]`` cosine between each unit ray ``directions [H, W, 3]`` and the camera's
    viewing axis −Z of ``c2w [4, 4]``: a point at distance ``t`` on the ray is at depth
    ``t · cos`` along −Z."""
    d = np.asarray(directions, dtype=np.float64)
    return -(d @ np.asarray(c2w, dtype=np.float64)[:3, 2])


def normalised_depth(depth_sum: np.ndarray, opacity: np.ndarray, cosines: np.ndarray):
    """``D̂ = (Σ wᵢtᵢ / Σ wᵢ) · cos`` (``[H, W]`` float32), 0 where ``Σ wᵢ = 0``.

    Args:
        depth_sum: ``[H, W]`` the integrator's depth ``Σ wᵢ tᵢ`` (not normalised).
        opacity: ``[H, W]`` ``Σ wᵢ``.
        cosines: ``[H, W]`` :func:`ray_cosines`.
    """
    s, o = np.asarray(depth_sum, np.float64), np.asarray(opacity, np.float64)
    t = np.divide(s, o, out=np.zeros_like(s), where=o > 0)
    z = np.where(np.isfinite(t), t, 0.0) * np.asarray(cosines, np.float64)
    return z.astype(np.float32)


def back_project(depth: np.ndarray, mask: np.ndarray, c2w: np.ndarray, focal: float):
    """World points ``[m, 3]`` of the pixels in ``mask [H, W]`` at depth ``depth [H, W]``
    (along −Z) of the camera ``c2w`` (OpenGL, pixel centres at ``(i + 0.5, j + 0.5)``), in
    row-major pixel order."""
    h, w = depth.shape
    j, i = np.nonzero(mask)
    z = np.asarray(depth, np.float64)[j, i]
    cam = np.stack([(i + 0.5 - 0.5 * w) / focal * z, -(j + 0.5 - 0.5 * h) / focal * z, -z], axis=-1)
    c2w = np.asarray(c2w, dtype=np.float64)
    return cam @ c2w[:3, :3].T + c2w[:3, 3]


def subsample(points: np.ndarray, n_max: int) -> np.ndarray:
    """Every k-th row of ``points`` (``k = ceil(len / n_max)``): at most ``n_max``, fixed."""
    k = max(1, -(-len(points) // n_max))
    return points[::k]


def _mean(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if x.size else None


def view_metrics(
    pred_depth: np.ndarray,
    pred_opacity: np.ndarray,
    gt_depth: np.ndarray | None,
    gt_alpha: np.ndarray,
    scale: float,
) -> dict:
    """One view's image-space figures (``[H, W]`` arrays; ``gt_depth`` None: no depth) →
    ``{depth_error, depth_within, opacity_error, floaters}``, None where nothing to average."""
    a = np.asarray(gt_alpha, np.float64)
    o = np.asarray(pred_opacity, np.float64)
    out = {
        "opacity_error": _mean(np.abs(o - a)),
        "floaters": _mean(o[a == 0.0]),
        "depth_error": None,
        "depth_within": None,
    }
    if gt_depth is not None:
        d = np.asarray(gt_depth, np.float64)
        sel = (a >= SURFACE_ALPHA) & (d > 0)
        err = np.abs(np.asarray(pred_depth, np.float64) - d)[sel]
        out["depth_error"] = _mean(err)
        out["depth_within"] = _mean((err <= DEPTH_TOLERANCE * scale).astype(np.float64))
    return out


def surface_error(pred_points: np.ndarray, gt_points: np.ndarray, mesh) -> dict:
    """Both directions of the Chamfer distance of one view: ``surface_accuracy`` (mean
    distance of ``pred_points [m, 3]`` to ``mesh``) and ``surface_completeness`` (mean
    distance of ``gt_points [k, 3]``, on the visible mesh, to the nearest of ``pred_points``);
    the queried side subsampled (:func:`subsample`); None where a side has no point."""
    from scipy.spatial import cKDTree
    from trimesh.proximity import closest_point

    out = {"surface_accuracy": None, "surface_completeness": None}
    if len(pred_points):
        queried = subsample(pred_points, ACCURACY_POINTS)
        out["surface_accuracy"] = float(np.mean(closest_point(mesh, queried)[1]))
        if len(gt_points):
            dist, _ = cKDTree(pred_points).query(subsample(gt_points, COMPLETENESS_POINTS))
            out["surface_completeness"] = float(np.mean(dist))
    return out


def score_view(
    pred_depth, pred_opacity, gt_depth, gt_alpha, c2w, focal: float, truth: GeometryTruth
) -> dict:
    """Every figure of one view (:data:`PER_VIEW_KEYS`) from its ``[H, W]`` arrays as saved."""
    out = view_metrics(pred_depth, pred_opacity, gt_depth, gt_alpha, truth.scale)
    out.update(
        surface_error_or_none(pred_depth, pred_opacity, gt_depth, gt_alpha, c2w, focal, truth)
    )
    return out


def surface_error_or_none(pred_depth, pred_opacity, gt_depth, gt_alpha, c2w, focal, truth):
    """:func:`surface_error` of one view's back-projected points; both None without a mesh."""
    if truth.mesh is None or gt_depth is None:
        return {"surface_accuracy": None, "surface_completeness": None}
    pred = back_project(pred_depth, np.asarray(pred_opacity) >= SURFACE_ALPHA, c2w, focal)
    visible = (np.asarray(gt_alpha) >= SURFACE_ALPHA) & (np.asarray(gt_depth) > 0)
    return surface_error(pred, back_project(gt_depth, visible, c2w, focal), truth.mesh)


def summary(per_view: list[dict], truth: GeometryTruth | None) -> dict:
    """Each figure's mean over the views that have it (None where none does), and why the
    depth-based and the surface figures are missing when they are."""
    truth, out = known(truth), {}
    for k in PER_VIEW_KEYS:
        vals = [v[k] for v in per_view if v.get(k) is not None]
        out[k] = float(np.mean(vals)) if vals else None
    if truth.reason is not None:
        out["geometry_reason"] = truth.reason
    if truth.mesh_reason is not None:
        out["surface_reason"] = truth.mesh_reason
    return out


def array_paths(out_dir: Path, k: int) -> dict[str, Path]:
    """The four arrays saved beside view ``k``'s PNGs."""
    out_dir = Path(out_dir)
    return {
        "pred_depth": out_dir / f"render_{k:03d}_depth.npy",
        "pred_opacity": out_dir / f"render_{k:03d}_opacity.npy",
        "gt_depth": out_dir / f"gt_{k:03d}_depth.npy",
        "gt_alpha": out_dir / f"gt_{k:03d}_alpha.npy",
    }


def save_view_arrays(out_dir: Path, k: int, arrays: dict) -> dict[str, str]:
    """Write view ``k``'s arrays (float32 ``[H, W]``; a None entry is not written) → each
    written file's name and the sha256 of its bytes (hashed as written, not read back)."""
    import hashlib
    import io

    written = {}
    for name, path in array_paths(out_dir, k).items():
        if arrays.get(name) is not None:
            buf = io.BytesIO()
            np.save(buf, np.asarray(arrays[name], dtype=np.float32), allow_pickle=False)
            path.write_bytes(buf.getvalue())
            written[path.name] = hashlib.sha256(buf.getvalue()).hexdigest()
    return written


def load_view_arrays(out_dir: Path, k: int) -> dict:
    """View ``k``'s saved arrays (None where a file is absent: no ground-truth depth)."""
    return {
        name: np.load(p, allow_pickle=False) if p.is_file() else None
        for name, p in array_paths(out_dir, k).items()
    }


def score_views(
    out_dir: Path,
    depth_sum: np.ndarray,
    opacity: np.ndarray,
    cosines: np.ndarray,
    gt_alpha: np.ndarray,
    poses: np.ndarray,
    focal: float,
    truth: GeometryTruth | None,
) -> tuple[list[dict], list[Path]]:
    """Normalise, save and score every view (``[n, H, W]`` arrays; ``poses [n, 4, 4]``); the
    figures come from the float32 arrays exactly as saved (``.npy`` is lossless: :func:`recompute`
    from the files gives them). Returns ``(per_view figures, {file name: sha256})``."""
    truth = known(truth)
    per_view, files = [], {}
    for k in range(len(opacity)):
        arrays = {
            "pred_depth": normalised_depth(depth_sum[k], opacity[k], cosines[k]),
            "pred_opacity": np.asarray(opacity[k], np.float32),
            "gt_depth": None if truth.depth is None else truth.depth[k],
            "gt_alpha": np.asarray(gt_alpha[k], np.float32),
        }
        files.update(save_view_arrays(out_dir, k, arrays))
        saved = {n: None if a is None else np.asarray(a, np.float32) for n, a in arrays.items()}
        per_view.append(score_view(**saved, c2w=poses[k], focal=focal, truth=truth))
    return per_view, files


def recompute(out_dir: Path, poses: np.ndarray, focal: float, truth: GeometryTruth) -> dict:
    """The summary figures recomputed from the arrays saved under ``out_dir`` (as
    :func:`score_views` wrote them), for anyone checking a record."""
    per_view = []
    for k in range(len(poses)):
        saved = load_view_arrays(out_dir, k)
        if saved["gt_depth"] is None and truth.depth is not None:
            raise FileNotFoundError(f"{array_paths(out_dir, k)['gt_depth']} is missing")
        per_view.append(score_view(**saved, c2w=poses[k], focal=focal, truth=truth))
    return summary(per_view, truth)


def score_rendered(out_dir: Path, depth_sum, opacity, data, truth: GeometryTruth | None):
    """:func:`score_views` of a split's rendered views: ``depth_sum`` and ``opacity``
    ``[n, H, W]`` as the integrator returned them, ``data`` the split's
    :class:`~nvsbench.bench.cell.data.RayBatch` (its unit rays, cameras and alpha)."""
    n, h, w = data.image_shape
    if data.cameras is None:
        raise ValueError("geometry needs the views' cameras: build the rays with rays_from_images")
    poses = data.cameras.poses.detach().cpu().numpy().astype(np.float64)
    dirs = data.rays.directions.detach().cpu().numpy().reshape(n, h, w, 3)
    cosines = np.stack([ray_cosines(dirs[k], poses[k]) for k in range(n)])
    alpha = data.alpha.detach().cpu().numpy().reshape(n, h, w)
    return score_views(
        out_dir, depth_sum, opacity, cosines, alpha, poses, data.cameras.focal, truth
    )
