"""Brick meshes: proportions, stud pitch, scene composition, fit in the scene box."""

import numpy as np
import pytest
import trimesh

from nvsbench.scenes.bricks import (
    BRICK_HEIGHT,
    FIT_HALF_EXTENT,
    MATERIALS,
    PITCH,
    SCENES,
    STUD_HEIGHT,
    STUD_RADIUS,
    brick,
    build_scene,
)


def test_brick_body_and_studs_on_a_regular_pitch():
    m = brick(4, 2, corner=(1.0, 2.0, 3.0))
    bodies = m.split(only_watertight=False)
    assert len(bodies) == 1 + 8  # one box body, eight studs
    body = max(bodies, key=lambda b: b.volume)
    np.testing.assert_allclose(body.bounds[:, 2], [3.0, 3.0 + BRICK_HEIGHT])
    np.testing.assert_allclose(body.extents[:2], [4 * PITCH, 2 * PITCH], atol=0.05)
    studs = [b for b in bodies if b is not body]
    centres = np.array(sorted((b.bounds.mean(0) for b in studs), key=tuple))
    np.testing.assert_allclose(
        sorted(set(np.round(centres[:, 0], 6))), 1.0 + PITCH * (np.arange(4) + 0.5)
    )
    np.testing.assert_allclose(
        sorted(set(np.round(centres[:, 1], 6))), 2.0 + PITCH * (np.arange(2) + 0.5)
    )
    for s in studs:
        np.testing.assert_allclose(
            s.bounds[:, 2], [3.0 + BRICK_HEIGHT, 3.0 + BRICK_HEIGHT + STUD_HEIGHT]
        )
        assert s.extents[0] == pytest.approx(2 * STUD_RADIUS, rel=0.02)
    assert not brick(1, 1, with_studs=False).split(only_watertight=False)[1:]
    with pytest.raises(ValueError, match="at least 1x1"):
        brick(0, 2)


@pytest.mark.parametrize("name", sorted(SCENES))
def test_scenes_fit_the_box(name):
    s = build_scene(name)
    lo, hi = s.bounds
    assert (lo >= -FIT_HALF_EXTENT - 1e-9).all() and (hi <= FIT_HALF_EXTENT + 1e-9).all()
    assert (hi - lo).max() == pytest.approx(2 * FIT_HALF_EXTENT)  # scaled to fill the box
    np.testing.assert_allclose(lo + hi, 0.0, atol=1e-9)  # centred
    m = s.combined_mesh()
    assert isinstance(m, trimesh.Trimesh) and len(m.faces) == sum(
        len(p.mesh.faces) for p in s.parts
    )
    assert m.visual.face_colors.shape == (len(m.faces), 4)


def test_truck_composition():
    s = build_scene("lego_truck")
    colours = {p.material.name for p in s.parts}
    saturated = {"red", "blue", "yellow", "green"}
    assert saturated <= colours
    # Four wheels: the large black cylinders.
    wheels = [
        p
        for p in s.parts
        if p.material.name == "black"
        and p.mesh.extents[0] > 0.1
        and abs(p.mesh.extents[0] - p.mesh.extents[2]) < 1e-6
    ]
    assert len(wheels) == 4
    assert not s.has_transparency


def test_glass_scene_has_semi_transparent_parts():
    s = build_scene("lego_glass")
    glass = [p for p in s.parts if p.material.transparent]
    assert len(glass) >= 1
    assert all(0.0 < p.material.base_color[3] < 1.0 for p in glass)
    assert s.has_transparency


def test_plastic_materials_are_dielectrics_glossy_or_matte():
    for m in MATERIALS.values():
        assert m.metallic == 0.0
        assert 0.0 < m.roughness <= 1.0
        assert all(0.0 <= c <= 1.0 for c in m.base_color)
    # The ordinary plastics are glossy (specular highlights: view dependence); the matte_*
    # variants (lego_city's matte plastics and prints) sit at the rough end.
    for name, m in MATERIALS.items():
        if name.startswith(("matte_", "print_matte")):
            assert m.roughness >= 0.8, name
        else:
            assert m.roughness <= 0.5, name


def test_unknown_scene_lists_choices():
    with pytest.raises(KeyError, match=r"unknown scene 'house'.*lego_brick.*lego_truck"):
        build_scene("house")
