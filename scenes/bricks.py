"""Lego-like meshes from trimesh primitives, and the scenes built from them.

Parts are designed on the stud grid (one stud pitch = 1 design unit, Z up, the ground at
``z = 0``) with real brick proportions; a finished scene is centred and scaled uniformly so its
bounding box fits inside ``[-FIT_HALF_EXTENT, FIT_HALF_EXTENT]^3``, which leaves a margin inside
the scene box ``SCENE_AABB = [-1, 1]^3`` that datasets record in their metadata.

Materials are plastic-like PBR (dielectric, moderately glossy, so highlights move with the
viewer: view dependence), plus one semi-transparent "glass" material rendered with alpha
blending. Scenes are registered in :data:`SCENES`; :func:`build_scene` looks one up by name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import trimesh

# --- Brick proportions, in stud pitches (a real brick: 8 mm pitch, 9.6 mm tall body, studs
# 4.8 mm across and 1.7 mm tall). ---
PITCH = 1.0
BRICK_HEIGHT = 1.2
PLATE_HEIGHT = BRICK_HEIGHT / 3.0
STUD_RADIUS = 0.3
STUD_HEIGHT = 0.2
# Each body is inset by this much on every side so neighbouring bricks show a seam.
BRICK_GAP = 0.02
# Polygon counts: enough to read as round at 64-128 px, few enough to render fast.
STUD_SECTIONS = 16
WHEEL_SECTIONS = 32

# Finished scenes fit in [-FIT_HALF_EXTENT, FIT_HALF_EXTENT]^3, a margin inside the scene box.
FIT_HALF_EXTENT = 0.9
SCENE_AABB = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])


@dataclass(frozen=True)
class Material:
    """A glTF metallic-roughness material. ``base_color`` is linear RGBA in [0, 1]."""

    name: str
    base_color: tuple[float, float, float, float]
    metallic: float = 0.0
    roughness: float = 0.35
    transparent: bool = False


# Saturated plastic colours (linear RGB; the renderer's shader gamma-encodes its output).
PLASTIC_ROUGHNESS = 0.35
MATERIALS: dict[str, Material] = {
    m.name: m
    for m in [
        Material("red", (0.80, 0.04, 0.03, 1.0), roughness=PLASTIC_ROUGHNESS),
        Material("blue", (0.02, 0.12, 0.70, 1.0), roughness=PLASTIC_ROUGHNESS),
        Material("yellow", (0.95, 0.70, 0.02, 1.0), roughness=PLASTIC_ROUGHNESS),
        Material("green", (0.03, 0.45, 0.06, 1.0), roughness=PLASTIC_ROUGHNESS),
        Material("white", (0.85, 0.85, 0.85, 1.0), roughness=PLASTIC_ROUGHNESS),
        Material("black", (0.03, 0.03, 0.03, 1.0), roughness=0.5),
        Material("grey", (0.25, 0.27, 0.28, 1.0), roughness=0.45),
        Material("window", (0.05, 0.10, 0.20, 1.0), roughness=0.1),
        # Semi-transparent: alpha-blended, glossy, light blue.
        Material("glass", (0.55, 0.80, 0.95, 0.35), roughness=0.05, transparent=True),
    ]
}


@dataclass
class Part:
    """One mesh with one material."""

    mesh: trimesh.Trimesh
    material: Material


@dataclass
class BrickScene:
    """A named list of parts in one world frame (Z up)."""

    name: str
    parts: list[Part] = field(default_factory=list)

    def add(self, mesh: trimesh.Trimesh, material: str) -> None:
        if material not in MATERIALS:
            raise KeyError(f"unknown material {material!r}; available: {sorted(MATERIALS)}")
        self.parts.append(Part(mesh, MATERIALS[material]))

    @property
    def bounds(self) -> np.ndarray:
        """``[2, 3]`` bounding box of all parts."""
        b = np.stack([p.mesh.bounds for p in self.parts])
        return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])

    @property
    def has_transparency(self) -> bool:
        return any(p.material.transparent for p in self.parts)

    def fit_to_box(self, half_extent: float = FIT_HALF_EXTENT) -> BrickScene:
        """Centre the scene on the origin and scale it uniformly to fit ``[-h, h]^3`` (in place)."""
        lo, hi = self.bounds
        centre = 0.5 * (lo + hi)
        scale = half_extent / (0.5 * (hi - lo).max())
        transform = trimesh.transformations.scale_matrix(scale)
        transform[:3, 3] = -scale * centre
        for p in self.parts:
            p.mesh.apply_transform(transform)
        return self

    def combined_mesh(self) -> trimesh.Trimesh:
        """All parts concatenated, with per-face colours from their materials (for ``mesh.ply``)."""
        meshes = []
        for p in self.parts:
            m = p.mesh.copy()
            rgba = np.clip(np.round(np.asarray(p.material.base_color) * 255), 0, 255)
            m.visual = trimesh.visual.ColorVisuals(m, face_colors=rgba.astype(np.uint8))
            meshes.append(m)
        return trimesh.util.concatenate(meshes)


# --- Primitives (design units; every part is given by its min corner on the stud grid) ---


def box(size, corner) -> trimesh.Trimesh:
    """Axis-aligned box with extents ``size`` and its minimum corner at ``corner``."""
    size = np.asarray(size, dtype=np.float64)
    m = trimesh.creation.box(extents=size)
    m.apply_translation(np.asarray(corner, dtype=np.float64) + 0.5 * size)
    return m


def studs(nx: int, ny: int, corner, top_z: float) -> list[trimesh.Trimesh]:
    """Cylindrical studs on a regular pitch over an ``nx × ny`` footprint, standing on ``top_z``."""
    out = []
    for i in range(nx):
        for j in range(ny):
            s = trimesh.creation.cylinder(
                radius=STUD_RADIUS, height=STUD_HEIGHT, sections=STUD_SECTIONS
            )
            s.apply_translation(
                [
                    corner[0] + (i + 0.5) * PITCH,
                    corner[1] + (j + 0.5) * PITCH,
                    top_z + 0.5 * STUD_HEIGHT,
                ]
            )
            out.append(s)
    return out


def brick(
    nx: int, ny: int, corner=(0.0, 0.0, 0.0), height: float = BRICK_HEIGHT, with_studs: bool = True
) -> trimesh.Trimesh:
    """An ``nx × ny`` brick (or plate, ``height=PLATE_HEIGHT``): box body plus studs on top.

    The body occupies ``[x, x+nx] × [y, y+ny] × [z, z+height]`` (inset by ``BRICK_GAP``
    horizontally) for ``corner = (x, y, z)``; studs sit on the top face on the stud pitch.
    """
    if nx < 1 or ny < 1:
        raise ValueError(f"brick footprint must be at least 1x1, got {nx}x{ny}")
    x, y, z = (float(c) for c in corner)
    parts = [
        box(
            [nx * PITCH - 2 * BRICK_GAP, ny * PITCH - 2 * BRICK_GAP, height],
            [x + BRICK_GAP, y + BRICK_GAP, z],
        )
    ]
    if with_studs:
        parts += studs(nx, ny, (x, y), z + height)
    return trimesh.util.concatenate(parts)


def wheel(centre, radius: float, width: float) -> trimesh.Trimesh:
    """A cylinder with its axis along world Y, centred at ``centre``."""
    m = trimesh.creation.cylinder(radius=radius, height=width, sections=WHEEL_SECTIONS)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1.0, 0.0, 0.0]))
    m.apply_translation(centre)
    return m


# --- Scenes ---


def lego_brick() -> BrickScene:
    """One red 2×4 brick."""
    s = BrickScene("lego_brick")
    s.add(brick(4, 2), "red")
    return s.fit_to_box()


def _truck_parts(s: BrickScene, cab_window: str) -> None:
    """A small, poorly drawn truck along +X: chassis, cab with windows, cargo bed, four wheels."""
    wheel_r, wheel_w = 0.8, 0.8
    chassis_z = 0.6
    bed_z = chassis_z + PLATE_HEIGHT
    # Chassis plate and a front bumper.
    s.add(brick(10, 4, (0, 0, chassis_z), PLATE_HEIGHT, with_studs=False), "grey")
    s.add(box([0.3, 4.0, 0.5], [10.0, 0.0, chassis_z - 0.1]), "black")
    # Wheels with yellow hubs, and axles under the chassis.
    for x in (2.0, 8.0):
        sides = ((-0.5 * wheel_w, -wheel_w - 0.05), (4 + 0.5 * wheel_w, 4 + wheel_w + 0.05))
        for y, hub_y in sides:
            s.add(wheel([x, y, wheel_r], wheel_r, wheel_w), "black")
            s.add(wheel([x, hub_y, wheel_r], 0.35, 0.1), "yellow")
        s.add(wheel([x, 2.0, wheel_r], 0.15, 4.0), "grey")
    # Cab: red lower body, blue upper body with windows, white roof with studs.
    s.add(brick(3, 4, (7, 0, bed_z), with_studs=False), "red")
    upper_z = bed_z + BRICK_HEIGHT
    s.add(brick(3, 4, (7, 0, upper_z), with_studs=False), "blue")
    s.add(brick(3, 4, (7, 0, upper_z + BRICK_HEIGHT), PLATE_HEIGHT), "white")
    win_z, win_h = upper_z + 0.2, 0.8
    s.add(box([0.06, 3.2, win_h], [10.0 - BRICK_GAP, 0.4, win_z]), cab_window)  # windscreen
    for y in (-0.04 + BRICK_GAP, 4.0 - BRICK_GAP - 0.02):  # side windows
        s.add(box([1.6, 0.06, win_h], [7.9, y, win_z]), cab_window)
    # Headlights.
    for y in (0.6, 3.4):
        s.add(
            wheel([10.0, y, bed_z + 0.6], 0.25, 0.1).apply_transform(
                trimesh.transformations.rotation_matrix(
                    np.pi / 2, [0, 0, 1], [10.0, y, bed_z + 0.6]
                )
            ),
            "white",
        )
    # Cargo bed: yellow floor with studs, side and back walls, a green crate.
    s.add(brick(7, 4, (0, 0, bed_z), PLATE_HEIGHT), "yellow")
    wall_z = bed_z + PLATE_HEIGHT
    s.add(brick(6, 1, (0, 0, wall_z)), "yellow")
    s.add(brick(6, 1, (0, 3, wall_z)), "yellow")
    s.add(brick(1, 2, (0, 1, wall_z)), "yellow")
    s.add(brick(2, 2, (3, 1, wall_z)), "green")


def lego_truck() -> BrickScene:
    """A small Lego truck in several saturated colours, dark opaque windows."""
    s = BrickScene("lego_truck")
    _truck_parts(s, cab_window="window")
    return s.fit_to_box()


def lego_glass() -> BrickScene:
    """A small house with semi-transparent glass windows and coloured bricks inside.

    Through the glass a view ray meets a thin semi-transparent surface and then an opaque one:
    the "glass" density profile of the 1D study, in 3D.
    """
    s = BrickScene("lego_glass")
    s.add(brick(8, 8, (0, 0, 0), PLATE_HEIGHT), "green")  # base plate
    z0 = PLATE_HEIGHT
    n_layers, window_layers = 4, (1, 2)
    for layer in range(n_layers):
        z = z0 + layer * BRICK_HEIGHT
        top = layer == n_layers - 1
        window_row = layer in window_layers
        # Back wall (y = 6..7) and left wall (x = 1..2): full.
        s.add(brick(6, 1, (1, 6, z), with_studs=top), "white")
        s.add(brick(1, 5, (1, 1, z), with_studs=top), "white")
        # Front wall (y = 1..2) with a window opening at x = 3..6 in the window layers.
        if window_row:
            s.add(brick(1, 1, (2, 1, z), with_studs=False), "white")
            s.add(brick(1, 1, (6, 1, z), with_studs=False), "white")
        else:
            s.add(brick(5, 1, (2, 1, z), with_studs=top), "white")
        # Right wall (x = 6..7) with a window opening at y = 3..5 in the window layers.
        if window_row:
            s.add(brick(1, 1, (6, 2, z), with_studs=False), "white")
            s.add(brick(1, 1, (6, 5, z), with_studs=False), "white")
        else:
            s.add(brick(1, 4, (6, 2, z), with_studs=top), "white")
    # Glass panes filling the openings, centred in the wall thickness.
    zw = z0 + window_layers[0] * BRICK_HEIGHT
    hw = len(window_layers) * BRICK_HEIGHT
    s.add(box([3.0 - 2 * BRICK_GAP, 0.2, hw], [3 + BRICK_GAP, 1.4, zw]), "glass")
    s.add(box([0.2, 2.0 - 2 * BRICK_GAP, hw], [6.4, 3 + BRICK_GAP, zw]), "glass")
    # Inside, seen through the glass: a red 2×2 brick with a yellow 1×2 on top.
    s.add(brick(2, 2, (3, 3, z0)), "red")
    s.add(brick(1, 2, (3, 3, z0 + BRICK_HEIGHT)), "yellow")
    # A stepped roof flush with the walls, so the windows stay visible from above.
    zr = z0 + n_layers * BRICK_HEIGHT
    s.add(brick(6, 6, (1, 1, zr), PLATE_HEIGHT, with_studs=False), "red")
    s.add(brick(4, 4, (2, 2, zr + PLATE_HEIGHT), PLATE_HEIGHT, with_studs=False), "red")
    s.add(brick(2, 2, (3, 3, zr + 2 * PLATE_HEIGHT), PLATE_HEIGHT), "red")
    return s.fit_to_box()


SCENES: dict[str, Callable[[], BrickScene]] = {
    "lego_brick": lego_brick,
    "lego_truck": lego_truck,
    "lego_glass": lego_glass,
}


def build_scene(name: str) -> BrickScene:
    """Build a registered scene by name (a clear error lists the available names)."""
    if name not in SCENES:
        raise KeyError(f"unknown scene {name!r}; available scenes: {sorted(SCENES)}")
    return SCENES[name]()
