"""Lego-like meshes from trimesh primitives, and the scenes built from them.

Parts are designed on the stud grid (one stud pitch = 1 design unit, Z up, the ground at
``z = 0``) with real brick proportions; a finished scene is centred and scaled uniformly so its
bounding box fits inside ``[-FIT_HALF_EXTENT, FIT_HALF_EXTENT]^3``, which leaves a margin inside
the scene box ``SCENE_AABB = [-1, 1]^3`` that datasets record in their metadata.

Materials are plastic-like PBR (dielectric, moderately glossy, so highlights move with the
viewer: view dependence; ``glossy_*`` and ``matte_*`` variants at the ends of the roughness
range), plus one semi-transparent "glass" material rendered with alpha blending. A part may
carry a printed texture (:mod:`scenes.textures`): an sRGB image mapped by its mesh's UVs, which
multiplies the material's base colour. Scenes are registered in :data:`SCENES`;
:func:`build_scene` looks one up by name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import trimesh
from PIL import Image

from nvsbench.scenes import textures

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
GLOSSY_ROUGHNESS = 0.08
MATTE_ROUGHNESS = 0.9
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
        # The ends of the roughness range: sharp moving highlights / none.
        Material("glossy_red", (0.80, 0.04, 0.03, 1.0), roughness=GLOSSY_ROUGHNESS),
        Material("glossy_yellow", (0.95, 0.70, 0.02, 1.0), roughness=GLOSSY_ROUGHNESS),
        Material("glossy_blue", (0.02, 0.12, 0.70, 1.0), roughness=GLOSSY_ROUGHNESS),
        Material("matte_white", (0.85, 0.85, 0.85, 1.0), roughness=MATTE_ROUGHNESS),
        Material("matte_green", (0.03, 0.45, 0.06, 1.0), roughness=MATTE_ROUGHNESS),
        Material("matte_grey", (0.25, 0.27, 0.28, 1.0), roughness=MATTE_ROUGHNESS),
        Material("matte_brown", (0.20, 0.08, 0.02, 1.0), roughness=MATTE_ROUGHNESS),
        # Printed parts: white base colour, so the texture shows as printed.
        Material("print_matte", (1.0, 1.0, 1.0, 1.0), roughness=MATTE_ROUGHNESS),
        Material("print_glossy", (1.0, 1.0, 1.0, 1.0), roughness=GLOSSY_ROUGHNESS),
    ]
}


@dataclass
class Part:
    """One mesh with one material, optionally printed: ``texture`` is an sRGB ``uint8``
    ``[H, W, 3]`` image mapped by the mesh's UVs (``mesh.visual.uv``)."""

    mesh: trimesh.Trimesh
    material: Material
    texture: np.ndarray | None = None


@dataclass
class BrickScene:
    """A named list of parts in one world frame (Z up)."""

    name: str
    parts: list[Part] = field(default_factory=list)

    def add(
        self,
        mesh: trimesh.Trimesh,
        material: str,
        texture: np.ndarray | None = None,
        uv: np.ndarray | None = None,
    ) -> None:
        """Add a part; a printed one passes ``texture`` ``[H, W, 3]`` and per-vertex ``uv``
        ``[V, 2]`` (glTF convention, v = 0 at the image's top row)."""
        if material not in MATERIALS:
            raise KeyError(f"unknown material {material!r}; available: {sorted(MATERIALS)}")
        if (texture is None) != (uv is None):
            raise ValueError("a printed part needs both texture and uv")
        if texture is not None:
            if uv.shape != (len(mesh.vertices), 2):
                raise ValueError(f"uv must be [{len(mesh.vertices)}, 2], got {uv.shape}")
            mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(texture))
        self.parts.append(Part(mesh, MATERIALS[material], texture))

    def print_on(self, texture: np.ndarray, corner, u_axis, v_axis, material="print_matte"):
        """Print ``texture`` on the quad ``corner + [0, 1] u_axis + [0, 1] v_axis`` (a decal
        just in front of a face; see :func:`scenes.textures.decal`)."""
        mesh, uv = textures.decal(corner, u_axis, v_axis)
        self.add(mesh, material, texture, uv)

    @property
    def bounds(self) -> np.ndarray:
        """``[2, 3]`` bounding box of all parts."""
        b = np.stack([p.mesh.bounds for p in self.parts])
        return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])

    @property
    def has_transparency(self) -> bool:
        return any(p.material.transparent for p in self.parts)

    @property
    def has_textures(self) -> bool:
        return any(p.texture is not None for p in self.parts)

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


# --- lego_city: a harder scene (printed detail, thin parts, glossy / matte, glass) ---

# Footprint of the city's base plate, in studs (the plate is square).
CITY_SIZE = 16
# Diameter of the thin parts (antenna, lamp posts, railings, billboard legs), design units.
# The city is scaled by FIT_HALF_EXTENT / (CITY_SIZE / 2) ≈ 0.11 per unit; from the scene's
# cameras (radius 3.6, 40° field of view, 100 px: ~0.026 world units per pixel at the
# origin) this is ~1.3 px wide, 1-2 px from the far to the near side of the city.
THIN_DIAMETER = 0.3
# Rods are this many-sided prisms: round enough at one or two pixels.
ROD_SECTIONS = 8
# Height of the tower's mast above its roof, design units.
MAST_HEIGHT = 2.5


def rod(p0, p1, diameter: float = THIN_DIAMETER) -> trimesh.Trimesh:
    """A thin cylinder from ``p0`` to ``p1``."""
    segment = np.asarray([p0, p1], dtype=np.float64)
    return trimesh.creation.cylinder(radius=0.5 * diameter, segment=segment, sections=ROD_SECTIONS)


def side_quads(lo, hi, margin: float = 0.0) -> list[tuple]:
    """``(corner, u_axis, v_axis)`` of the four vertical faces of the box ``[lo, hi]``, inset by
    ``margin`` on each edge, each facing out (``u × v`` is the outward normal, ``v`` is +Z):
    the -Y, +X, +Y, -X faces in that order."""
    (x0, y0, z0), (x1, y1, z1) = np.asarray(lo, float), np.asarray(hi, float)
    m, up = margin, np.array([0.0, 0.0, z1 - z0 - 2 * margin])
    return [
        ((x0 + m, y0, z0 + m), (x1 - x0 - 2 * m, 0, 0), up),
        ((x1, y0 + m, z0 + m), (0, y1 - y0 - 2 * m, 0), up),
        ((x1 - m, y1, z0 + m), (-(x1 - x0 - 2 * m), 0, 0), up),
        ((x0, y1 - m, z0 + m), (0, -(y1 - y0 - 2 * m), 0), up),
    ]


def _city_tower(s: BrickScene, x: float, y: float) -> None:
    """A 4×4 tower of matte white bricks with printed windows, a rooftop railing and a mast."""
    z0, n_floors = PLATE_HEIGHT, 5
    for k in range(n_floors):
        s.add(brick(4, 4, (x, y, z0 + k * BRICK_HEIGHT), with_studs=False), "matte_white")
    top = z0 + n_floors * BRICK_HEIGHT
    lo = (x + BRICK_GAP, y + BRICK_GAP, z0)
    hi = (x + 4 - BRICK_GAP, y + 4 - BRICK_GAP, top)
    for quad in side_quads(lo, hi, margin=0.1):
        s.print_on(textures.facade(5, 2 * n_floors, wall="white", glass="black"), *quad)
    s.add(brick(4, 4, (x, y, top), PLATE_HEIGHT), "matte_grey")
    roof = top + PLATE_HEIGHT
    # Railing: posts at every stud corner of the edge, two rails along each side.
    a, b = x + 0.2, x + 3.8
    c, d = y + 0.2, y + 3.8
    corners = [(a, c), (b, c), (b, d), (a, d)]
    for (xa, ya), (xb, yb) in zip(corners, corners[1:] + corners[:1], strict=True):
        for h in (0.45, 0.9):
            s.add(rod((xa, ya, roof + h), (xb, yb, roof + h)), "glossy_yellow")
        for t in np.linspace(0.0, 1.0, 4, endpoint=False):
            px, py = xa + t * (xb - xa), ya + t * (yb - ya)
            s.add(rod((px, py, roof), (px, py, roof + 0.9)), "glossy_yellow")
    # Mast with two cross-bars and a red tip.
    mx, my = x + 2.0, y + 2.0
    s.add(rod((mx, my, roof), (mx, my, roof + MAST_HEIGHT)), "matte_grey")
    for h, w in ((roof + 0.55 * MAST_HEIGHT, 0.9), (roof + 0.8 * MAST_HEIGHT, 0.6)):
        s.add(rod((mx - w, my, h), (mx + w, my, h)), "matte_grey")
    s.add(box([0.35, 0.35, 0.35], [mx - 0.175, my - 0.175, roof + MAST_HEIGHT]), "glossy_red")


def _city_shop(s: BrickScene, x: float, y: float) -> None:
    """A glossy red shop with a printed sign and a striped awning facing -Y."""
    z0 = PLATE_HEIGHT
    s.add(brick(5, 4, (x, y, z0), with_studs=False), "glossy_red")
    s.add(brick(5, 4, (x, y, z0 + BRICK_HEIGHT), with_studs=False), "glossy_red")
    s.add(brick(5, 4, (x, y, z0 + 2 * BRICK_HEIGHT), PLATE_HEIGHT), "matte_white")
    front = y + BRICK_GAP
    # Door and shop window printed on the lower front, the sign on the upper front.
    s.print_on(
        textures.facade(3, 1, wall="brick"), (x + 0.3, front, z0 + 0.1), (4.4, 0, 0), (0, 0, 1.0)
    )
    s.print_on(
        textures.sign("CAFE 42", fg="white", bg="blue"),
        (x + 0.3, front, z0 + 1.5),
        (4.4, 0, 0),
        (0, 0, 0.8),
        material="print_glossy",
    )
    # Awning: a thin slanted slab, striped on top.
    z_aw = z0 + 1.35
    slab = box([4.6, 1.0, 0.06], [x + 0.2, y - 1.0, z_aw])
    slab.apply_transform(trimesh.transformations.rotation_matrix(-0.35, [1, 0, 0], [x, y, z_aw]))
    s.add(slab, "matte_white")
    tilt = np.array([0.0, np.cos(0.35), -np.sin(0.35)])
    corner = np.array([x + 0.2, y, z_aw + 0.06]) - tilt * 1.0
    s.print_on(textures.stripes(10), corner, (4.6, 0, 0), tilt * 1.0)
    # Side faces printed with the shop's number board.
    for corner, u, v in side_quads(
        (x + BRICK_GAP, y, z0), (x + 5 - BRICK_GAP, y + 4, z0 + 2.4), margin=0.3
    )[1::2]:
        s.print_on(textures.sign("42", fg="yellow", bg="black", width=128), corner, u, v)


def _city_greenhouse(s: BrickScene, x: float, y: float) -> None:
    """A glass greenhouse on a green plate, with bricks and a tree inside."""
    s.add(brick(5, 5, (x, y, PLATE_HEIGHT), PLATE_HEIGHT), "matte_green")
    z0 = 2 * PLATE_HEIGHT
    s.add(brick(2, 2, (x + 0.5, y + 0.5, z0)), "glossy_yellow")
    s.add(brick(1, 2, (x + 3.0, y + 2.5, z0)), "glossy_blue")
    _tree(s, x + 3.5, y + 1.2, z0, height=1.8)
    s.add(box([4.6, 4.6, 2.6], [x + 0.2, y + 0.2, z0]), "glass")


def _tree(s: BrickScene, x: float, y: float, z: float, height: float = 2.5) -> None:
    s.add(box([0.3, 0.3, 0.4 * height], [x - 0.15, y - 0.15, z]), "matte_brown")
    cone = trimesh.creation.cone(radius=0.3 * height, height=0.7 * height, sections=12)
    cone.apply_translation([x, y, z + 0.3 * height])
    s.add(cone, "matte_green")


def _city_billboard(s: BrickScene, x: float, y: float) -> None:
    """A printed billboard on two thin legs, a checkered plaza and trees."""
    # Printed over the base plate's print: one decal offset higher, so the two never z-fight.
    plaza_z = PLATE_HEIGHT + textures.DECAL_OFFSET
    s.print_on(textures.checker(12), (x, y, plaza_z), (5, 0, 0), (0, 5, 0))
    z_board = PLATE_HEIGHT + 2.2
    for lx in (x + 0.8, x + 4.2):
        s.add(rod((lx, y + 2.5, PLATE_HEIGHT), (lx, y + 2.5, z_board)), "matte_grey")
    s.add(box([4.6, 0.12, 1.4], [x + 0.2, y + 2.44, z_board]), "matte_white")
    for corner, u, v in (
        ((x + 0.25, y + 2.44, z_board + 0.05), (4.5, 0, 0), (0, 0, 1.3)),
        ((x + 4.75, y + 2.56, z_board + 0.05), (-4.5, 0, 0), (0, 0, 1.3)),
    ):
        s.print_on(textures.sign("NVS BENCH", fg="black", bg="yellow"), corner, u, v)
    for tx, ty in ((x + 1.0, y + 4.2), (x + 4.0, y + 4.2), (x + 2.5, y + 0.9)):
        _tree(s, tx, ty, PLATE_HEIGHT, height=1.6)


def _city_street(s: BrickScene) -> None:
    """Lamp posts at the junction's corners and a glossy taxi with a checkered band."""
    lo, hi = CITY_SIZE / 3, 2 * CITY_SIZE / 3
    for lx, ly in (
        (lo - 0.4, lo - 0.4),
        (hi + 0.4, lo - 0.4),
        (hi + 0.4, hi + 0.4),
        (lo - 0.4, hi + 0.4),
    ):
        s.add(rod((lx, ly, PLATE_HEIGHT), (lx, ly, PLATE_HEIGHT + 3.0)), "matte_grey")
        s.add(box([0.4, 0.4, 0.25], [lx - 0.2, ly - 0.2, PLATE_HEIGHT + 3.0]), "white")
    # Cars on the roads: a taxi with a checkered band, a blue car with white stripes.
    mid = CITY_SIZE / 2
    _city_car(s, (mid + 1.2, 3.0), "glossy_yellow", textures.checker(12, ("black", "yellow")))
    _city_car(s, (mid - 1.2, 12.5), "glossy_blue", textures.stripes(6, ("blue", "white")))
    _city_car(
        s,
        (3.0, mid + 1.2),
        "glossy_red",
        textures.stripes(8, ("white", "red"), vertical=False),
        along_y=True,
    )


def _city_car(s: BrickScene, centre, colour: str, band: np.ndarray, along_y=False) -> None:
    """A small glossy car on its wheels, a printed band along both sides."""
    cx, cy = centre
    cz = PLATE_HEIGHT + 0.35
    length, width = (1.3, 2.6) if along_y else (2.6, 1.3)
    lo = np.array([cx - length / 2, cy - width / 2, cz])
    s.add(box([length, width, 0.55], lo), colour)
    cab = np.array([length, width]) * (0.5 if along_y else 1.0, 1.0 if along_y else 0.5)
    s.add(box([*(cab * 1.0), 0.45], [cx - cab[0] / 2, cy - cab[1] / 2, cz + 0.55]), colour)
    sides = side_quads(lo + [0, 0, 0.1], lo + [length, width, 0.45])
    for corner, u, v in sides[1::2] if along_y else sides[0::2]:
        s.print_on(band, corner, u, v, "print_glossy")
    for a in (-0.8, 0.8):
        for b in (-0.7, 0.7):
            if along_y:
                w = wheel([0, 0, 0], 0.3, 0.2).apply_transform(
                    trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1])
                )
                s.add(w.apply_translation([cx + b, cy + a, cz]), "black")
            else:
                s.add(wheel([cx + a, cy + b, cz], 0.3, 0.2), "black")


def lego_city() -> BrickScene:
    """A city block on a 16×16 printed base plate: a crossroads with road markings, a tower
    with printed windows, rooftop railing and mast, a glossy shop with signs and a striped
    awning, a glass greenhouse, a billboard on thin legs, lamp posts, trees and a taxi.

    Much finer image detail than lego_truck (measured by :mod:`scenes.detail`): printed
    textures, parts one or two pixels wide at 100 px, glossy and matte plastics, and one
    semi-transparent part (the greenhouse) with opaque parts inside.
    """
    s = BrickScene("lego_city")
    n = CITY_SIZE
    s.add(brick(n, n, (0, 0, 0), PLATE_HEIGHT, with_studs=False), "matte_grey")
    s.print_on(
        textures.road_map(),
        (BRICK_GAP, BRICK_GAP, PLATE_HEIGHT),
        (n - 2 * BRICK_GAP, 0, 0),
        (0, n - 2 * BRICK_GAP, 0),
    )
    block = n / 3  # the roads take the middle third each way; buildings sit in the corners
    _city_tower(s, 0.6, 0.6)
    _city_shop(s, 2 * block + 0.2, 1.1)
    _city_greenhouse(s, 0.2, 2 * block + 0.2)
    _city_billboard(s, 2 * block + 0.2, 2 * block + 0.2)
    _city_street(s)
    return s.fit_to_box()


SCENES: dict[str, Callable[[], BrickScene]] = {
    "lego_brick": lego_brick,
    "lego_truck": lego_truck,
    "lego_glass": lego_glass,
    "lego_city": lego_city,
}


def build_scene(name: str) -> BrickScene:
    """Build a registered scene by name (a clear error lists the available names)."""
    if name not in SCENES:
        raise KeyError(f"unknown scene {name!r}; available scenes: {sorted(SCENES)}")
    return SCENES[name]()
