"""Rendering pins the camera convention end to end: pixels, depth and alpha are where
scenes.cameras says, checked against the mesh with trimesh (projection, ray casting,
closest-point distance)."""

import numpy as np
import pytest
import torch
import trimesh

from nvsbench.scenes.bricks import MATERIALS, BrickScene, box, build_scene
from nvsbench.scenes.cameras import (
    focal_from_fov,
    generate_rays,
    look_at,
    project_points,
    sphere_point,
)
from nvsbench.scenes.render import render_views

RES = 48
FOCAL = focal_from_fov(RES, np.radians(40.0))
# Off-centre targets so the object does not simply project to the image centre.
TARGETS = [(0.3, -0.2, 0.1), (-0.25, 0.15, -0.1), (0.0, 0.3, 0.2)]
EYES = [sphere_point(3.2, az, el) for az, el in [(0.3, 0.5), (2.2, 0.9), (4.0, 0.25)]]
# Depth back-projected through the pose lands on the mesh within this distance (world units;
# a pixel spans ~0.06 units here, the depth buffer resolves ~1e-5 at this distance).
SURFACE_TOL = 1e-3
CENTROID_TOL_PX = 1.5  # perspective and the studs (top only) move it ~1 px
# Cameras this many times farther, zoomed in as much: same image size, ~orthographic.
FAR_SCALE = 10.0


@pytest.fixture(scope="module")
def truck_views():
    scene = build_scene("lego_truck")
    poses = np.stack([look_at(e, t) for e, t in zip(EYES, TARGETS, strict=True)])
    rgba, depth = render_views(scene, poses, RES, RES, FOCAL)
    mesh = scene.combined_mesh()
    casts = [_raycast(mesh, p) for p in poses]  # slow (no embree): once per module
    return mesh, poses, rgba, depth, casts


def _raycast(mesh, pose):
    o, d = generate_rays(torch.as_tensor(pose), RES, RES, FOCAL, dtype=torch.float64)
    o, d = o.reshape(-1, 3).numpy(), d.reshape(-1, 3).numpy()
    locs, ray_idx, _ = mesh.ray.intersects_location(o, d, multiple_hits=False)
    dist = np.full(len(o), np.inf)
    dist[ray_idx] = np.linalg.norm(locs - o[ray_idx], axis=-1)
    return dist.reshape(RES, RES), o.reshape(RES, RES, 3), d.reshape(RES, RES, 3)


def test_alpha_centroid_at_projected_centre():
    """The brick is nearly point-symmetric about its box centre, so seen from far away (nearly
    orthographic, where a centrally symmetric silhouette has the projected centre as its
    centroid) its alpha centroid is the projected box centre."""
    scene = build_scene("lego_brick")
    mesh = scene.combined_mesh()
    poses = np.stack([look_at(e * FAR_SCALE, t) for e, t in zip(EYES, TARGETS, strict=True)])
    rgba, _ = render_views(scene, poses, RES, RES, FOCAL * FAR_SCALE)
    centre = mesh.bounds.mean(axis=0)
    j, i = np.mgrid[0:RES, 0:RES] + 0.5
    for pose, img in zip(poses, rgba, strict=True):
        (px,), _ = project_points(centre[None], pose, RES, RES, FOCAL * FAR_SCALE)
        assert np.hypot(*(px - [RES / 2, RES / 2])) > 3.0  # off-centre, so the test can fail
        a = img[..., 3]
        centroid = np.array([(a * i).sum(), (a * j).sum()]) / a.sum()
        assert np.linalg.norm(centroid - px) < CENTROID_TOL_PX


def test_silhouette_matches_ray_casting(truck_views):
    _, _, rgba, _, casts = truck_views
    j, i = np.mgrid[0:RES, 0:RES] + 0.5
    for img, (cast, _, _) in zip(rgba, casts, strict=True):
        hit = np.isfinite(cast)
        covered = img[..., 3] > 0.5
        assert hit.sum() > 100
        assert (hit != covered).mean() < 0.03  # disagreement only along edges
        a = img[..., 3]
        np.testing.assert_allclose(
            [(a * i).sum() / a.sum(), (a * j).sum() / a.sum()],
            [i[hit].mean(), j[hit].mean()],
            atol=0.2,
        )


def test_depth_backprojects_onto_mesh(truck_views):
    mesh, poses, rgba, depth, casts = truck_views
    for pose, img, dep, (cast, o, d) in zip(poses, rgba, depth, casts, strict=True):
        assert (dep[img[..., 3] == 0] == 0).all()  # background depth is 0
        assert ((dep > 0) == np.isfinite(cast)).mean() > 0.999  # hit iff the centre ray hits
        interior = dep > 0
        cos = d @ -pose[:3, 2]  # angle between each ray and the camera's -Z axis
        pts = o + (dep / cos)[..., None] * d
        _, dist, _ = trimesh.proximity.closest_point(mesh, pts[interior])
        assert dist.max() < SURFACE_TOL
        # Along the ray the rendered depth is the ray-cast distance to the first surface.
        err = np.abs(dep / cos - cast)[interior & np.isfinite(cast)]
        assert np.quantile(err, 0.99) < SURFACE_TOL


def test_premultiplication_undone():
    scene = build_scene("lego_brick")
    pose = look_at(sphere_point(3.2, 0.7, 0.6))
    rgba, _ = render_views(scene, pose[None], RES, RES, FOCAL)
    img = rgba[0]
    a = img[..., 3]
    edge = np.argwhere((a > 0.15) & (a < 0.85))
    assert len(edge) > 10
    straight_err, premult_err = [], []
    for y, x in edge:
        win = (slice(max(y - 2, 0), y + 3), slice(max(x - 2, 0), x + 3))
        inside = a[win] == 1.0
        if not inside.any():
            continue
        interior_red = img[win][..., 0][inside].mean()
        straight_err.append(abs(img[y, x, 0] - interior_red))
        premult_err.append(abs(img[y, x, 0] * a[y, x] - interior_red))
    assert len(straight_err) > 10
    assert np.median(straight_err) < 0.1
    assert np.median(straight_err) < 0.3 * np.median(premult_err)


def test_glass_alpha_is_its_opacity():
    """Over the background a glass pane's coverage is its material alpha (the two-background
    matting undoes the blending's alpha²)."""
    s = BrickScene("pane")
    s.add(box([1.0, 0.1, 1.0], [-0.5, -0.05, -0.5]), "glass")
    pose = look_at(sphere_point(3.0, -np.pi / 2, 0.0))
    rgba, depth = render_views(s, pose[None], RES, RES, FOCAL)
    centre = rgba[0, RES // 2 - 4 : RES // 2 + 4, RES // 2 - 4 : RES // 2 + 4]
    np.testing.assert_allclose(centre[..., 3], MATERIALS["glass"].base_color[3], atol=2 / 255)
    assert depth[0, RES // 2, RES // 2] == pytest.approx(2.95, abs=0.01)


def test_fast_opaque_path_matches_two_background_matting():
    scene = build_scene("lego_brick")
    pose = look_at(sphere_point(3.2, 1.1, 0.4))[None]
    fast, d1 = render_views(scene, pose, RES, RES, FOCAL, two_backgrounds=False)
    ref, d2 = render_views(scene, pose, RES, RES, FOCAL, two_backgrounds=True)
    np.testing.assert_allclose(fast[..., 3], ref[..., 3], atol=1.5 / 255)
    covered = ref[..., 3] > 0.25
    np.testing.assert_allclose(fast[..., :3][covered], ref[..., :3][covered], atol=0.02)
    np.testing.assert_array_equal(d1, d2)


def test_glass_scene_shows_interior_through_glass():
    scene = build_scene("lego_glass")
    assert scene.has_transparency
    no_glass = BrickScene("no_glass", [p for p in scene.parts if not p.material.transparent])
    pose = look_at(sphere_point(4.0, -np.pi / 2 + 0.2, 0.15))[None]
    with_g, _ = render_views(scene, pose, RES, RES, FOCAL)
    without, _ = render_views(no_glass, pose, RES, RES, FOCAL)
    diff = np.abs(with_g[..., :3] - without[..., :3]).max(-1)
    # The glass tints a window-sized region; the rest of the image is unchanged.
    assert 10 < (diff > 0.05).sum() < 0.2 * RES * RES
    assert np.median(diff) < 0.01


def test_render_input_checks():
    with pytest.raises(ValueError, match=r"\[N, 4, 4\]"):
        render_views(build_scene("lego_brick"), np.eye(4), RES, RES, FOCAL)


def test_materials_are_view_dependent():
    """A Lambertian surface under fixed world lights has one colour from every view; the
    plastic's specular lobe makes the same surface point change colour with the viewer."""
    s = BrickScene("slab")
    s.add(box([1.6, 1.6, 0.1], [-0.8, -0.8, -0.1]), "blue")
    poses = np.stack([look_at(sphere_point(3.0, az, 0.7)) for az in np.linspace(0, 6, 8)])
    rgba, _ = render_views(s, poses, RES, RES, FOCAL)
    top_centre = np.zeros((1, 3))
    colours = []
    for pose, img in zip(poses, rgba, strict=True):
        (px,), _ = project_points(top_centre, pose, RES, RES, FOCAL)
        x, y = np.floor(px).astype(int)
        assert img[y, x, 3] == 1.0
        colours.append(img[y, x, :3])
    colours = np.array(colours)
    assert np.ptp(colours, axis=0).max() > 0.05


def test_draw_order_is_the_scenes_so_renders_repeat():
    """Two coplanar surfaces: which one shows is decided by the draw order, and that must be
    the scene's (pyrender iterates its node sets in memory-address order, which made a few
    edge pixels change from process to process). The same box in red and in blue: listing
    them the other way round shows the other colour, everywhere on the box."""
    pose = look_at(sphere_point(3.2, 0.7, 0.6))[None]
    shown = []
    for order in (("red", "blue"), ("blue", "red")):
        s = BrickScene("coplanar")
        for name in order:
            s.add(box([1.0, 1.0, 1.0], [-0.5, -0.5, -0.5]), name)
        rgba, _ = render_views(s, pose, RES, RES, FOCAL)
        inside = rgba[0, ..., 3] == 1.0
        assert inside.sum() > 100
        red_minus_blue = rgba[0, ..., 0][inside] - rgba[0, ..., 2][inside]
        assert (red_minus_blue > 0).all() or (red_minus_blue < 0).all()  # one colour only
        shown.append("red" if red_minus_blue.mean() > 0 else "blue")
    assert shown[0] != shown[1]


def test_scene_graph_has_one_opaque_node_and_ordered_lights():
    """The mechanism behind repeatable renders: opaque parts in one mesh node, transparent
    ones in another, and light nodes that iterate in :data:`LIGHTS` order in any process."""
    from nvsbench.scenes.render import LIGHTS, _pyrender_scene

    sc = _pyrender_scene(build_scene("lego_glass"))
    kinds = sorted(n.mesh.is_transparent for n in sc.mesh_nodes)
    assert kinds == [False, True]
    intensities = [n.light.intensity for n in sc.light_nodes]
    assert intensities == [i for _, i in LIGHTS]
