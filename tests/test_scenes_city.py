"""lego_city: deterministic, depth on its mesh, printed textures visible, glass in straight
alpha, and more fine detail than lego_truck (scenes.detail, checked on analytic images)."""

import numpy as np
import pyrender
import pytest
import torch
import trimesh
from conftest import scene_config

from nvsbench.scenes import textures
from nvsbench.scenes.bricks import BrickScene, Part, build_scene
from nvsbench.scenes.cameras import focal_from_fov, generate_rays, look_at, sphere_point
from nvsbench.scenes.detail import (
    detail_measures,
    down_up_psnr,
    downsample2,
    gradient_energy,
    upsample2,
)
from nvsbench.scenes.generate import camera_poses, resolve_config
from nvsbench.scenes.render import _pyrender_scene, render_views

RES = 48
FOCAL = focal_from_fov(RES, np.radians(40.0))
# Back-projected depth lands on the mesh within this distance (world units; a pixel spans
# ~0.05 units here and the depth buffer resolves ~1e-5).
SURFACE_TOL = 1e-3
# Views of the city: from the south-west, high above, and low from the north-east.
CITY_EYES = [sphere_point(3.6, az, el) for az, el in [(-2.3, 0.5), (0.4, 1.2), (0.9, 0.15)]]
# Detail ranking: both scenes at lego_city's resolution, on the first views of their test orbits.
DETAIL_RES, DETAIL_VIEWS = 100, 6


@pytest.fixture(scope="module")
def city():
    scene = build_scene("lego_city")
    poses = np.stack([look_at(e) for e in CITY_EYES])
    rgba, depth = render_views(scene, poses, RES, RES, FOCAL)
    return scene, poses, rgba, depth


def test_city_has_every_kind_of_part():
    scene = build_scene("lego_city")
    assert scene.has_textures and scene.has_transparency
    assert sum(p.material.transparent for p in scene.parts) == 1
    roughness = {p.material.roughness for p in scene.parts}
    assert min(roughness) <= 0.1 and max(roughness) >= 0.9  # glossy and matte
    assert len(scene.parts) > 50
    lo, hi = scene.bounds
    assert np.all(lo >= -1.0) and np.all(hi <= 1.0)


def test_city_renders_deterministically(city):
    scene, poses, rgba, depth = city
    again_rgba, again_depth = render_views(build_scene("lego_city"), poses, RES, RES, FOCAL)
    np.testing.assert_array_equal(rgba, again_rgba)
    np.testing.assert_array_equal(depth, again_depth)


def test_city_depth_back_projects_onto_its_mesh(city):
    scene, poses, rgba, depth = city
    mesh = scene.combined_mesh()
    for pose, img, dep in zip(poses, rgba, depth, strict=True):
        assert (dep[img[..., 3] == 0] == 0).all()  # background depth is 0
        hit = dep > 0
        assert hit.mean() > 0.15
        o, d = generate_rays(torch.as_tensor(pose), RES, RES, FOCAL, dtype=torch.float64)
        o, d = o.numpy(), d.numpy()
        cos = d @ -pose[:3, 2]
        pts = o + (dep / cos)[..., None] * d
        _, dist, _ = trimesh.proximity.closest_point(mesh, pts[hit])
        assert np.quantile(dist, 0.999) < SURFACE_TOL


def _two_tiles(texture):
    """Two unit quads side by side facing -Y, the left one printed with ``texture``."""
    s = BrickScene("tiles")
    s.print_on(texture, (-1.05, 0.0, -0.5), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    plain, _ = textures.decal((0.05, 0.0, -0.5), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    s.add(plain, "print_matte")
    return s


def test_printed_face_varies_where_a_plain_one_does_not():
    s = _two_tiles(textures.stripes(8, ("black", "white")))
    pose = look_at(sphere_point(3.0, -np.pi / 2, 0.0))
    rgba, _ = render_views(s, pose[None], RES, RES, FOCAL)
    grey = rgba[0, ..., :3].mean(-1)
    rows = slice(RES // 2 - 4, RES // 2 + 4)
    left, right = grey[rows, 8:20], grey[rows, 28:40]
    # The tiles span ~22 px each, either side of a 2 px gap at the centre.
    assert (rgba[0, rows, 8:20, 3] == 1.0).all() and (rgba[0, rows, 28:40, 3] == 1.0).all()
    assert left.std() > 0.2  # the stripes show, at ~1.5 px each
    assert right.std() < 0.01  # the same material unprinted is flat


def test_city_textures_are_visible(city):
    scene, poses, rgba, _ = city
    plain = BrickScene("plain", [Part(p.mesh, p.material) for p in scene.parts])
    assert not plain.has_textures
    unprinted, _ = render_views(plain, poses, RES, RES, FOCAL)
    diff = np.abs(rgba[..., :3] - unprinted[..., :3]).max(-1)
    covered = rgba[..., 3] > 0
    assert (diff[covered] > 0.1).mean() > 0.3  # the prints cover much of the city


def test_city_glass_is_straight_alpha_over_both_backgrounds(city):
    """Composited over black and over white, the stored straight RGBA reproduces what
    pyrender draws over each background (supersample 1: no averaging in between), including
    where only the glass covers a pixel (0 < alpha < 1)."""
    scene, poses, _, _ = city
    pose = poses[2]  # low: the greenhouse stands against the sky
    rgba, _ = render_views(scene, pose[None], RES, RES, FOCAL, supersample=1)
    sc = _pyrender_scene(scene)
    sc.add(pyrender.IntrinsicsCamera(FOCAL, FOCAL, RES / 2, RES / 2, 0.05, 20.0), pose=pose)
    renderer = pyrender.OffscreenRenderer(RES, RES)
    try:
        shots = []
        for bg in (0.0, 1.0):
            sc.bg_color = np.array([bg, bg, bg, 0.0])
            colour, _ = renderer.render(sc, flags=pyrender.RenderFlags.RGBA)
            shots.append(colour[..., :3].astype(np.float64) / 255.0)
    finally:
        renderer.delete()
    rgb, a = rgba[0, ..., :3].astype(np.float64), rgba[0, ..., 3:].astype(np.float64)
    np.testing.assert_allclose(rgb * a, shots[0], atol=1.5 / 255)
    np.testing.assert_allclose(rgb * a + (1 - a), shots[1], atol=1.5 / 255)
    partial = (a[..., 0] > 0.1) & (a[..., 0] < 0.9)
    assert partial.sum() > 20  # glass over the background, not only antialiased edges
    # Straight colour of glass over the sky is the glass's own (light) colour, not darkened
    # in proportion to its coverage as premultiplied colour would be.
    assert np.median(rgb[partial].mean(-1)) > 0.5


def test_detail_measures_on_analytic_images():
    flat = np.full((2, 8, 8, 3), 0.3)
    assert gradient_energy(flat) == 0.0
    assert down_up_psnr(flat) > 100.0  # exact reconstruction (the MSE floor caps it)
    # A one-pixel checkerboard: every difference is ±1 (energy 1 + 1); 2x2 averages are 0.5,
    # so down-up gives 0.5 everywhere: MSE 0.25, PSNR 10 log10(4).
    checker = (np.indices((8, 8)).sum(0) % 2).astype(float)[None, ..., None].repeat(3, -1)
    assert gradient_energy(checker) == pytest.approx(2.0)
    assert down_up_psnr(checker) == pytest.approx(10 * np.log10(4.0))
    # Bilinear up-sampling reproduces a linear ramp away from the clamped edges.
    ramp = np.broadcast_to(np.arange(4.0)[None, None, :, None], (1, 4, 4, 1))
    up = upsample2(ramp)
    np.testing.assert_allclose(up[0, 2, 1:-1, 0], np.arange(1, 7) / 2 - 0.25)
    assert downsample2(up).shape == ramp.shape
    with pytest.raises(ValueError, match="even"):
        downsample2(np.zeros((1, 5, 4, 3)))


def _test_views(name: str) -> np.ndarray:
    cfg = resolve_config(scene_config(name, resolution=DETAIL_RES))
    poses = camera_poses(cfg)["test"][:DETAIL_VIEWS]
    focal = focal_from_fov(DETAIL_RES, np.radians(cfg["fov_deg"]))
    rgba, _ = render_views(build_scene(name), poses, DETAIL_RES, DETAIL_RES, focal)
    return rgba


def test_detail_measure_ranks_city_above_truck():
    city = detail_measures(_test_views("lego_city"))
    truck = detail_measures(_test_views("lego_truck"))
    print(f"detail at {DETAIL_RES} px: lego_city {city}, lego_truck {truck}")
    assert city["gradient_energy"] > 1.3 * truck["gradient_energy"]
    assert city["down_up_psnr"] < truck["down_up_psnr"] - 1.5
