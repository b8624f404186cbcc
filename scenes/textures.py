"""Printed textures for the brick scenes: decals, signs, stripes, drawn with Pillow.

Every texture is an sRGB ``uint8`` image ``[H, W, 3]`` (row 0 at the top), a pure function of
its arguments: the same call gives the same pixels (Pillow's built-in font, no system fonts).
:func:`decal` makes the flat, UV-mapped quad that carries one onto a brick face; the renderer
(:mod:`scenes.render`) gives such parts a base-colour texture.
"""

from __future__ import annotations

import numpy as np
import trimesh
from PIL import Image, ImageDraw, ImageFont

# Texture side in texels: fine enough that the printed detail is finer than a pixel of the
# 2x-supersampled render at 100 px, small enough to draw and upload in milliseconds.
TEXTURE_SIZE = 128
# sRGB colours of the prints (named so every texture reads from one palette).
INK = {
    "white": (245, 245, 240),
    "black": (20, 20, 22),
    "red": (200, 30, 25),
    "yellow": (250, 200, 20),
    "blue": (25, 70, 180),
    "sky": (120, 180, 230),
    "asphalt": (60, 62, 66),
    "grass": (50, 130, 45),
    "brick": (150, 60, 40),
    "cream": (235, 220, 180),
}
# Decals sit this far (design units) in front of the face they are printed on: ~0.004 world
# units in lego_city, ~0.15 px. Closer, a decal's edge pixels can change between two builds of
# the same scene (pyrender draws its nodes in set order, so depth near-ties resolve
# differently); why 0.04: docs/design.md §11.
DECAL_OFFSET = 0.04


def _canvas(width: int, height: int, colour: str) -> tuple[Image.Image, ImageDraw.ImageDraw]:
    img = Image.new("RGB", (width, height), INK[colour])
    return img, ImageDraw.Draw(img)


def _array(img: Image.Image) -> np.ndarray:
    return np.asarray(img, dtype=np.uint8).copy()


def stripes(n: int, colours=("red", "white"), size: int = TEXTURE_SIZE, vertical=True):
    """``n`` equal stripes cycling through ``colours`` (awnings, barriers, zebra crossings)."""
    img, draw = _canvas(size, size, colours[0])
    for k in range(n):
        lo, hi = round(k * size / n), round((k + 1) * size / n) - 1
        box = (lo, 0, hi, size - 1) if vertical else (0, lo, size - 1, hi)
        draw.rectangle(box, fill=INK[colours[k % len(colours)]])
    return _array(img)


def checker(n: int, colours=("black", "white"), size: int = TEXTURE_SIZE):
    """An ``n × n`` checkerboard (taxi bands, a plaza)."""
    img, draw = _canvas(size, size, colours[0])
    edges = [round(k * size / n) for k in range(n + 1)]
    for i in range(n):
        for j in range(n):
            if (i + j) % 2:
                box = (edges[i], edges[j], edges[i + 1] - 1, edges[j + 1] - 1)
                draw.rectangle(box, fill=INK[colours[1]])
    return _array(img)


def sign(text: str, fg: str = "white", bg: str = "red", width: int = 256, height: int = 64):
    """``text`` centred on a plain board with a border (shop signs, a billboard)."""
    img, draw = _canvas(width, height, bg)
    border = max(1, height // 16)
    draw.rectangle((0, 0, width - 1, height - 1), outline=INK[fg], width=border)
    font = ImageFont.load_default(size=int(height * 0.6))
    left, top, right, bottom = draw.textbbox((0, 0), text, font=font)
    pos = ((width - (right - left)) / 2 - left, (height - (bottom - top)) / 2 - top)
    draw.text(pos, text, fill=INK[fg], font=font)
    return _array(img)


def facade(cols: int, rows: int, wall: str = "cream", glass: str = "blue", size=TEXTURE_SIZE):
    """A wall with a ``cols × rows`` grid of framed windows (a building face)."""
    img, draw = _canvas(size, size, wall)
    cw, rh = size / cols, size / rows
    for i in range(cols):
        for j in range(rows):
            x0, y0 = i * cw + 0.2 * cw, j * rh + 0.2 * rh
            x1, y1 = (i + 1) * cw - 0.2 * cw, (j + 1) * rh - 0.25 * rh
            draw.rectangle((x0, y0, x1, y1), fill=INK[glass], outline=INK["black"], width=1)
            draw.line(((x0 + x1) / 2, y0, (x0 + x1) / 2, y1), fill=INK["white"], width=2)
    return _array(img)


def road_map(size: int = 2 * TEXTURE_SIZE, lanes: int = 2) -> np.ndarray:
    """The base plate's print: grass, a cross of asphalt roads with dashed centre lines and
    kerbs, and zebra crossings at the junction."""
    img, draw = _canvas(size, size, "grass")
    half = size // 2
    road = size // 6
    for horizontal in (False, True):
        box = (half - road, 0, half + road, size - 1)
        draw.rectangle(box if not horizontal else (0, box[0], size - 1, box[2]), INK["asphalt"])
    dash, gap = size // 32, size // 48
    for s in range(0, size, dash + gap):
        if abs(s + dash / 2 - half) < road + dash:  # keep the junction clear
            continue
        for lane in (-road // 2, road // 2):  # dashed lane lines, two lanes each way
            draw.rectangle((half + lane - 1, s, half + lane, s + dash), fill=INK["white"])
            draw.rectangle((s, half + lane - 1, s + dash, half + lane), fill=INK["white"])
    for off in (-3, 2):  # a double yellow centre line
        draw.rectangle((half + off, 0, half + off + 1, size - 1), fill=INK["yellow"])
        draw.rectangle((0, half + off, size - 1, half + off + 1), fill=INK["yellow"])
    kerb = max(1, size // 128)
    for edge in (half - road, half + road):
        draw.line((edge, 0, edge, size - 1), fill=INK["white"], width=kerb)
        draw.line((0, edge, size - 1, edge), fill=INK["white"], width=kerb)
    bar = size // 48
    for k in range(-lanes * 2, lanes * 2 + 1):  # zebra crossings on the four approaches
        x = half + k * 2 * bar
        for y0 in (half - road - 5 * bar, half + road + bar):
            draw.rectangle((x - bar // 2, y0, x + bar // 2, y0 + 4 * bar), fill=INK["white"])
            draw.rectangle((y0, x - bar // 2, y0 + 4 * bar, x + bar // 2), fill=INK["white"])
    _flower_beds(draw, size, road)
    return _array(img)


# Flowers per grass quadrant of the road map, and their colours: dots a pixel or two across
# in the renders, the finest printed detail of the city.
FLOWERS_PER_QUADRANT = 150
FLOWER_COLOURS = ("yellow", "red", "white")


def _flower_beds(draw: ImageDraw.ImageDraw, size: int, road: int) -> None:
    """Dots of colour on the four grass corners, at seeded positions (deterministic)."""
    rng = np.random.default_rng(0)
    corner = size // 2 - road
    for qx in (0, size - corner):
        for qy in (0, size - corner):
            xy = rng.integers(2, corner - 4, size=(FLOWERS_PER_QUADRANT, 2))
            for k, (x, y) in enumerate(xy):
                colour = INK[FLOWER_COLOURS[k % len(FLOWER_COLOURS)]]
                draw.rectangle((qx + x, qy + y, qx + x + 2, qy + y + 2), fill=colour)


def decal(corner, u_axis, v_axis) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A flat quad spanning ``corner + [0, 1] u_axis + [0, 1] v_axis`` and its UVs.

    The quad faces ``u_axis × v_axis`` and is pushed :data:`DECAL_OFFSET` along it, so it sits
    just in front of the face it is printed on. The image's top row maps to the ``v_axis``
    end and its left column to ``corner`` (text reads left to right along ``u_axis``).

    Returns:
        ``(mesh, uv)``: 4 vertices and 2 faces, ``uv`` ``[4, 2]`` in glTF convention (v = 0 at
        the image's top row).
    """
    c, u, v = (np.asarray(a, dtype=np.float64) for a in (corner, u_axis, v_axis))
    n = np.cross(u, v)
    c = c + DECAL_OFFSET * n / np.linalg.norm(n)
    vertices = np.stack([c, c + u, c + u + v, c + v])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    return trimesh.Trimesh(vertices, faces, process=False), uv


__all__ = ["INK", "checker", "decal", "facade", "road_map", "sign", "stripes"]
