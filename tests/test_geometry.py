"""Geometry metrics (bench/stats/geometry.py) against a generated scene's exact ground truth."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from nvsbench.bench.cell.data import rays_from_images
from nvsbench.bench.cell.evaluate import evaluate_views
from nvsbench.bench.stats import geometry as G
from nvsbench.scenes.blender import (
    DEPTH_SUFFIX,
    MESH_FILE,
    METADATA_FILE,
    load_blender,
    sha256_file,
)

N_TEST = 2


@pytest.fixture(scope="module")
def brick(lego_brick_32):
    """The 32 px lego_brick's test split, its rays and its geometry truth."""
    test = lego_brick_32.split("test")
    rays = rays_from_images(test.images, test.poses, test.focal, lego_brick_32.aabb)
    return lego_brick_32, test, rays, G.truth_from_dataset(lego_brick_32, N_TEST)


def _gt_points(test, k):
    visible = (test.images[k, ..., 3] >= G.SURFACE_ALPHA) & (test.depths[k] > 0)
    return G.back_project(test.depths[k], visible, test.poses[k], test.focal), visible


def test_ground_truth_against_itself_gives_zero_everywhere(brick):
    ds, test, _, truth = brick
    for k in range(N_TEST):
        alpha, depth = test.images[k, ..., 3], test.depths[k]
        m = G.score_view(depth, alpha, depth, alpha, test.poses[k], test.focal, truth)
        assert m["depth_error"] == 0.0 and m["depth_within"] == 1.0
        assert m["opacity_error"] == 0.0 and m["floaters"] == 0.0
        # the predicted points are the ground truth's: none of the visible mesh is missed
        assert m["surface_completeness"] == 0.0
        # ... and they lie on the mesh (the next test: within a pixel's footprint)
        assert m["surface_accuracy"] < float(depth.max()) / test.focal


def test_ground_truth_points_lie_on_the_mesh_within_a_pixel_footprint(brick):
    from trimesh.proximity import closest_point

    _, test, _, truth = brick
    for k in range(N_TEST):
        pts, visible = _gt_points(test, k)
        assert len(pts) > 50
        dist = closest_point(truth.mesh, pts)[1]
        footprint = test.depths[k][visible] / test.focal  # one pixel's side at that depth
        assert (dist <= footprint).all(), float((dist / footprint).max())
        # a wrong camera convention (y not flipped) puts most of them off the surface
        flipped = G.back_project(test.depths[k], visible[::-1], test.poses[k], test.focal)
        assert np.mean(closest_point(truth.mesh, flipped)[1] > footprint) > 0.3


@pytest.mark.parametrize("delta", [0.005, 0.02, -0.3])
def test_a_depth_shifted_by_delta_gives_delta(brick, delta):
    ds, test, _, truth = brick
    alpha, depth = test.images[0, ..., 3], test.depths[0]
    m = G.view_metrics(depth + delta, alpha, depth, alpha, truth.scale)
    # float32 depths (~4 scene units): the sum's rounding is an ulp there, 4.8e-7
    assert m["depth_error"] == pytest.approx(abs(delta), abs=1e-6)
    tolerance = G.DEPTH_TOLERANCE * truth.scale  # 1 % of the box diagonal 2·√3
    assert truth.scale == pytest.approx(2 * np.sqrt(3))
    assert m["depth_within"] == (1.0 if abs(delta) <= tolerance else 0.0)
    assert m["opacity_error"] == 0.0


def test_a_covered_pixel_whose_centre_ray_misses_is_not_scored_on_depth():
    alpha = np.array([[1.0, 0.6], [0.0, 1.0]], np.float32)
    depth = np.array([[3.0, 0.0], [0.0, 4.0]], np.float32)  # (0, 1): covered, centre ray misses
    pred = np.array([[3.5, 9.0], [0.0, 4.0]], np.float32)
    m = G.view_metrics(pred, alpha, depth, alpha, 1.0)
    assert m["depth_error"] == pytest.approx(0.25)  # (0.5 + 0) / 2: the missed pixel left out
    assert m["depth_within"] == pytest.approx(0.5)


def test_a_floater_of_known_opacity_on_the_background_gives_that_opacity(brick):
    _, test, _, truth = brick
    alpha, depth = test.images[0, ..., 3], test.depths[0]
    background = alpha == 0
    assert background.sum() > 100
    opacity = alpha.copy()
    opacity[background] = 0.3  # a fog of opacity 0.3 everywhere on the background
    m = G.view_metrics(depth, opacity, depth, alpha, truth.scale)
    assert m["floaters"] == pytest.approx(0.3, rel=1e-6)
    assert m["opacity_error"] == pytest.approx(0.3 * background.mean(), rel=1e-6)
    # a floater on a quarter of the background: a quarter of it
    opacity = alpha.copy()
    bg = np.flatnonzero(background)
    opacity.flat[bg[::4]] = 0.8
    m = G.view_metrics(depth, opacity, depth, alpha, truth.scale)
    assert m["floaters"] == pytest.approx(0.8 * len(bg[::4]) / len(bg), rel=1e-6)


def test_opacity_normalised_ray_distance_becomes_depth_along_minus_z(brick):
    _, test, rays, _ = brick
    from nvsbench.methods.camera import Camera
    from nvsbench.methods.integrators.splat import ray_distance_scale

    h, w = test.height, test.width
    dirs = rays.rays.directions.numpy().reshape(N_TEST, h, w, 3)
    origins = rays.rays.origins.numpy().reshape(N_TEST, h, w, 3)
    for k in range(N_TEST):
        cos = G.ray_cosines(dirs[k], test.poses[k])
        cam = Camera(torch.as_tensor(test.poses[k], dtype=torch.float32), test.focal, w, h)
        np.testing.assert_allclose(cos.ravel(), 1 / ray_distance_scale(cam).numpy(), rtol=1e-6)
        # a surface at distance t along each ray, rendered with opacity 0.4: Σwt = 0.4 t
        t = np.full((h, w), 3.0) + np.linspace(0, 1, h * w).reshape(h, w)
        z = G.normalised_depth(0.4 * t, np.full((h, w), 0.4), cos)
        points = origins[k] + t[..., None] * dirs[k]
        view = (points - test.poses[k][:3, 3]) @ test.poses[k][:3, :3]  # camera frame
        np.testing.assert_allclose(z, -view[..., 2], rtol=1e-5)
        back = G.back_project(z, np.ones((h, w), bool), test.poses[k], test.focal)
        np.testing.assert_allclose(back, points.reshape(-1, 3), atol=1e-5)
    # nothing rendered: the dataset's "no hit", 0
    assert G.normalised_depth(np.zeros((2, 2)), np.zeros((2, 2)), np.ones((2, 2))).max() == 0


def test_a_dataset_without_depth_gives_null_with_its_reason(brick, tmp_path):
    ds = brick[0]
    root = tmp_path / "elsewhere"
    shutil.copytree(ds.root, root)
    for p in root.rglob(f"*{DEPTH_SUFFIX}"):
        p.unlink()
    (root / MESH_FILE).unlink()
    (root / METADATA_FILE).unlink()  # a Blender folder from elsewhere: no metadata either
    other = load_blender(root)
    truth = G.truth_from_dataset(other, N_TEST)
    assert truth.depth is None and truth.mesh is None and "depth" in truth.reason
    test = other.split("test")
    alpha = test.images[0, ..., 3]
    view = G.score_view(alpha, alpha, None, alpha, test.poses[0], test.focal, truth)
    s = G.summary([view], truth)
    assert s["depth_error"] is None and s["surface_accuracy"] is None
    assert s["geometry_reason"] == truth.reason and "depth" in s["surface_reason"]
    assert s["opacity_error"] == 0.0 and s["floaters"] == 0.0  # mask figures from its alpha
    # a folder with depth but no mesh: depth figures, surface null with its reason
    shutil.copytree(ds.root, tmp_path / "no_mesh")
    (tmp_path / "no_mesh" / MESH_FILE).unlink()
    t2 = G.truth_from_dataset(load_blender(tmp_path / "no_mesh"), N_TEST)
    assert t2.depth is not None and MESH_FILE in t2.mesh_reason


def _fields():
    from nvsbench.methods.fields.gaussians import GaussianField
    from nvsbench.methods.fields.plenoxels import Plenoxels
    from nvsbench.methods.integrators.quadrature import Quadrature
    from nvsbench.methods.integrators.splat import Splat

    aabb = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]
    torch.manual_seed(0)
    return {
        "plenoxels-quadrature": (
            Plenoxels(aabb, resolution=9, sh_degree=0, init_density=5.0),
            Quadrature(32),
        ),
        "gaussians-splat": (GaussianField(aabb, n_init=200, sh_degree=0), Splat()),
    }


@pytest.mark.parametrize("name", ["plenoxels-quadrature", "gaussians-splat"])
def test_every_integrator_saves_arrays_that_reproduce_its_figures(brick, tmp_path, name):
    _, test, rays, truth = brick
    field, integrator = _fields()[name]
    ev = evaluate_views(field, integrator, rays, tmp_path, truth=truth)
    m = ev["metrics"]
    assert ev["protocol"]["geometry"]["name"] == G.PROTOCOL["name"]
    assert 0 <= ev["geometry_s"]
    for k in range(N_TEST):
        saved = G.load_view_arrays(tmp_path, k)
        assert all(a.shape == (test.height, test.width) for a in saved.values())
        assert all(a.dtype == np.float32 for a in saved.values())
        np.testing.assert_array_equal(saved["gt_depth"], test.depths[k])
        np.testing.assert_array_equal(saved["gt_alpha"], test.images[k, ..., 3])
        for p in G.array_paths(tmp_path, k).values():
            assert ev["files"][p.name] == sha256_file(p)
        for key in G.PER_VIEW_KEYS:
            assert m["per_view"][k][key] is not None, key
    again = G.recompute(tmp_path, test.poses[:N_TEST], test.focal, truth)
    for key in G.PER_VIEW_KEYS:
        assert again[key] == m[key], key
        assert m[key] == pytest.approx(np.mean([v[key] for v in m["per_view"]]))
    # the figures move when the saved arrays do: a tampered depth is seen
    p = G.array_paths(tmp_path, 0)["pred_depth"]
    np.save(p, np.load(p) + 0.5)
    assert (
        G.recompute(tmp_path, test.poses[:N_TEST], test.focal, truth)["depth_error"]
        != (m["depth_error"])
    )


def _integrator(name: str):
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from nvsbench.bench.config.catalog import CONFIG_DIR

    return instantiate(OmegaConf.load(CONFIG_DIR / "integrator" / f"{name}.yaml").impl)


def _all_integrators():
    from nvsbench.bench.config.catalog import every

    return every("integrator")


@pytest.mark.parametrize("name", _all_integrators())
def test_every_integrator_gives_depth_in_the_datasets_convention(brick, tmp_path, name):
    """Gaussians pair with every integrator (the rasteriser and, as a density field, the ray
    integrators): one field, every renderer, the same evaluation step, and each one's D̂ lies
    where the scene box is along the camera's −Z (a ray distance left unconverted, or Σwt not
    normalised, falls outside it at the box's edges and where the opacity is low)."""
    from nvsbench.methods.fields.gaussians import GaussianField

    _, test, rays, truth = brick
    torch.manual_seed(0)
    field = GaussianField([[-1.0] * 3, [1.0] * 3], n_init=40, sh_degree=0)
    ev = evaluate_views(field, _integrator(name), rays, tmp_path, truth=truth)
    m = ev["metrics"]
    for key in ("depth_error", "depth_within", "opacity_error", "floaters"):
        assert all(v[key] is not None for v in m["per_view"]), key
    for k in range(N_TEST):
        saved = G.load_view_arrays(tmp_path, k)
        hit = saved["pred_opacity"] > 0.05
        assert hit.any()
        # the camera's distance to the box's centre bounds where anything in the box can be
        dist = float(np.linalg.norm(test.poses[k][:3, 3]))
        z = saved["pred_depth"][hit]
        assert (z > dist - np.sqrt(3)).all() and (z < dist + np.sqrt(3)).all()


def test_without_truth_the_mask_figures_still_come_from_alpha(brick, tmp_path):
    _, _, rays, _ = brick
    field, integrator = _fields()["plenoxels-quadrature"]
    m = evaluate_views(field, integrator, rays, tmp_path)["metrics"]
    assert m["depth_error"] is None and m["geometry_reason"] == G.NO_TRUTH_REASON
    assert m["opacity_error"] is not None and m["floaters"] is not None
    assert not (tmp_path / "gt_000_depth.npy").exists()
    assert (tmp_path / "gt_000_alpha.npy").exists()


def test_subsampling_is_capped_and_fixed():
    pts = np.arange(3 * 5000, dtype=float).reshape(5000, 3)
    a, b = G.subsample(pts, 256), G.subsample(pts, 256)
    assert len(a) <= 256 and np.array_equal(a, b) and len(a) == 250  # every 20th of 5000
    assert len(G.subsample(pts[:100], 256)) == 100


# --- The report's geometry section, from synthetic records ---

N_VIEWS = 6  # enough (view, seed) pairs for a verdict (bench.verdicts.MIN_PAIRS)


def _geo_record(root, field, integ, psnr, depth_error, floaters, arrays=None, geometry=True):
    """test_report's record, with per-view geometry figures (and, given ``arrays``, two tiny
    saved views and their arrays for the grid)."""
    import json

    from PIL import Image
    from test_report import make_record

    from nvsbench.bench.records.results import write_json_atomic

    rng = np.random.default_rng(len(field) + 7 * len(integ))
    psnrs = [psnr + 0.1 * k + 0.01 * rng.random() for k in range(N_VIEWS)]
    path = make_record(root, field, integ, float(np.mean(psnrs)), per_view=psnrs)
    rec = json.loads(path.read_text())
    if geometry:
        for k, v in enumerate(rec["metrics"]["per_view"]):
            v |= {key: 0.5 for key in G.PER_VIEW_KEYS}
            v["depth_error"] = depth_error + 0.001 * k + 1e-4 * rng.random()
            v["floaters"] = floaters + 0.001 * k + 1e-4 * rng.random()
        pv = rec["metrics"]["per_view"]
        rec["metrics"] |= {key: float(np.mean([v[key] for v in pv])) for key in G.PER_VIEW_KEYS}
        rec["timing"] |= {"eval_s": 2.0, "geometry_s": 0.1}
        rec["dataset"] = {"aabb": [[-1, -1, -1], [1, 1, 1]]}
    write_json_atomic(path, rec)
    if arrays is not None:
        d = path.parent / "renders"
        d.mkdir(parents=True)
        for k in range(2):
            img = np.full((8, 8, 3), 200, np.uint8)
            Image.fromarray(img).save(d / f"gt_{k:03d}.png")
            Image.fromarray(img // 2).save(d / f"render_{k:03d}.png")
            G.save_view_arrays(d, k, arrays)


def test_the_report_geometry_section_renders_from_synthetic_records(tmp_path):
    from nvsbench.bench.report import writer as report

    results = tmp_path / "results"
    alpha = np.zeros((8, 8), np.float32)
    alpha[2:6, 2:6] = 1.0
    arrays = {
        "pred_depth": np.full((8, 8), 3.1, np.float32),
        "pred_opacity": alpha,
        "gt_depth": np.where(alpha > 0, 3.0, 0.0).astype(np.float32),
        "gt_alpha": alpha,
    }
    # nerf: quadrature better in colour, worse in depth (an opposite verdict); both fewer floaters
    _geo_record(results, "nerf", "quadrature", 25.0, 0.05, 0.01, arrays)
    _geo_record(results, "nerf", "ours_trapezoid", 24.0, 0.02, 0.03, arrays)
    _geo_record(results, "dvgo", "quadrature", 26.0, 0.04, 0.02, arrays)
    _geo_record(results, "dvgo", "ours_trapezoid", 26.5, 0.01, 0.02, arrays)
    _geo_record(results, "ngp", "quadrature", 26.0, 0, 0, geometry=False)  # an older record
    out = tmp_path / "reports" / "toy.md"
    assert report.main([str(results), "-o", str(out), "--html"]) == 0
    text = out.read_text()
    section = text[text.index("## Geometry") :]
    assert "### Geometry: scene `toy`" in section
    assert "1 ok record(s) carry no geometry" in section
    assert "5.0 % of a cell's evaluation time" in section
    # the depth heat map: the lowest in bold per field, Δ to it in brackets
    for field in ("dvgo", "nerf"):
        (line,) = [ln for ln in section.splitlines() if ln.startswith(f"| {field} ") and "**" in ln]
        ours, quad = line.split("|")[2:4]  # columns in sorted order: ours_trapezoid, quadrature
        assert ours.strip().startswith("**") and quad.strip().endswith("(+0.0300)")
    # verdicts on depth error: on nerf, ours_trapezoid (A) is lower than quadrature (B): better,
    # the opposite of its PSNR verdict (†); its floaters higher: worse, as its PSNR
    nerf = section[section.index("field `nerf`:") :]
    (row,) = [ln for ln in nerf.splitlines() if ln.startswith("| ours_trapezoid")][:1]
    assert "-0.0300 ▲† / +0.0200 ▼ " in row, row
    # every pair's Δ, CI and verdicts, in the CSV the section links
    pairs = pd.read_csv(out.parent / "toy_files" / "toy_geometry_pairs.csv")
    assert "(toy_files/toy_geometry_pairs.csv)" in section
    sel = pairs[
        (pairs.field == "nerf") & (pairs.figure == "depth error") & (pairs.A == "ours_trapezoid")
    ]
    assert len(sel) == 1
    r = sel.iloc[0]
    assert (r["A is"], r["A's PSNR is"], r["opposite"]) == ("better", "worse", "yes")
    line = next(ln for ln in section.splitlines() if ln.startswith("Opposite colour"))
    # each named with the field (or integrator) its pair shares
    assert line.startswith("Opposite colour and geometry verdicts: 2 of")
    assert "nerf: ours_trapezoid vs quadrature (depth error)" in line, line
    files = out.parent / "toy_files"
    assert (files / "toy_depth_heatmap.png").stat().st_size > 0
    assert (files / "toy_geometry_grid.png").stat().st_size > 0
    html = out.with_suffix(".html").read_text()
    assert "Geometry: scene" in html and "toy_depth_heatmap.png" in html


# --- nvs-report export / compare carry the geometry and recheck its verdicts ---


def _with_geometry(root, flip: bool = False):
    """test_reproduce's four cells with per-view depth error and floaters: depth error falls
    with PSNR (``flip``: nerf's two integrators swap depth errors, reversing their verdict)."""
    import json

    from test_reproduce import BASE, results

    from nvsbench.bench.records.results import find_records, write_json_atomic

    results(root)
    for rec in find_records(root)[0]:
        key = (rec["field"], rec["integrator"])
        if flip and rec["field"] == "nerf":
            key = ("nerf", "quadrature" if rec["integrator"] != "quadrature" else "ours_trapezoid")
        path = Path(rec.pop("_dir")) / "result.json"
        for k, v in enumerate(rec["metrics"]["per_view"]):
            v["depth_error"] = 1.0 / BASE[key][k]
            v["floaters"] = 0.01 * (k + 1) + (0.05 if rec["integrator"] == "quadrature" else 0)
        write_json_atomic(path, rec)
        json.loads(path.read_text())  # still a record
    return root


def test_export_and_compare_recheck_the_geometry_verdicts(tmp_path):
    from test_reproduce import results, run_compare

    from nvsbench.bench.report import writer as report

    ref = _with_geometry(tmp_path / "ref")
    ref_file = tmp_path / "ref.records.json.gz"
    assert report.main(["export", str(ref), str(ref_file)]) == 0
    # an identical rerun: every geometry verdict holds
    same = str(_with_geometry(tmp_path / "same"))
    rc, out, _ = run_compare(str(ref_file), same)
    assert rc == 0, out
    assert "geometry verdicts (depth_error, floaters): 8 of 8 rechecked: 8 hold, 0 changed" in out
    assert "4 of 4 verdicts rechecked and 8 of 8 on geometry, all hold" in out
    rc, out, _ = run_compare(str(ref_file), same, "--full")
    assert rc == 0 and "geometry comparisons (8: 8 hold, 0 changed, 0 reversed" in out
    # nerf's integrators swap depth errors: that depth verdict reverses, the exit status says so
    flipped = str(_with_geometry(tmp_path / "flip", flip=True))
    rc, out, _ = run_compare(str(ref_file), flipped)
    assert rc == 1 and "Verdicts that do not hold:" in out and "depth_error" in out
    rc, out, _ = run_compare(str(ref_file), flipped, "--full")
    assert rc == 1
    (line,) = [
        ln
        for ln in out.splitlines()
        if "| depth_error" in ln and "| nerf" in ln and "REVERSED" in ln
    ]
    assert "| better" in line and "| worse" in line
    # an older reference (no geometry) still loads: geometry simply not in it
    old = tmp_path / "old.records.json.gz"
    assert report.main(["export", str(results(tmp_path / "old")), str(old)]) == 0
    rc, out, _ = run_compare(str(old), str(tmp_path / "same"), "--full")
    assert rc == 0 and "Geometry not in the reference" in out


def test_the_opposite_verdicts_line_names_a_dozen_and_counts_the_rest():
    from nvsbench.bench.report.geometry import OPPOSITE_NAMED, opposite_line

    rows = [{"field": "dvgo", "A": f"a{k}", "B": "b", "figure": "floaters"} for k in range(20)]
    line = opposite_line(rows, 40, "x.csv")
    assert line.startswith("Opposite colour and geometry verdicts: 20 of 40: dvgo: a0 vs b")
    assert line.count(" vs ") == OPPOSITE_NAMED == 12
    assert line.endswith(f"; and {20 - OPPOSITE_NAMED} more (x.csv, column opposite).")
    assert opposite_line([], 5, "x.csv") == "Opposite colour and geometry verdicts: 0 of 5."
    one = [{"integrator": "quadrature", "n_color": 8, "A": "nerf", "B": "dvgo", "figure": "f"}]
    assert opposite_line(one, 1, "x.csv").endswith(": quadrature n_color=8: nerf vs dvgo (f).")
