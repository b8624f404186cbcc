"""Offscreen rendering of a :class:`~scenes.bricks.BrickScene`: RGBA + depth per camera.

pyrender renders headless on the CPU through EGL (Mesa llvmpipe). ``PYOPENGL_PLATFORM`` is set
to ``egl`` before pyrender is imported, only when the variable is unset, so a caller can still
choose another platform.

What comes out, per view:

- **RGBA, straight alpha**, float32 in [0, 1]. pyrender's colour over a transparent background
  is premultiplied (edge pixels have rgb ∝ alpha), and with alpha blending it writes a wrong
  alpha channel (blending multiplies the alpha by itself: ``a_s² + (1 − a_s)·a_d``). So a
  scene with transparent parts is rendered twice per view, over black and over white; the
  premultiplied colour is the over-black image ``C_b`` and the coverage is
  ``A = 1 − mean_rgb(C_w − C_b)`` (what the white background shows through), exact for any mix
  of opaque and blended surfaces. A scene of opaque parts only is rendered once: there the
  MSAA-resolved alpha channel is the coverage. Straight colour is ``C_b / A`` where ``A > 0``;
  the composite is ``rgb·a + (1 − a)``.
- **Anti-aliasing**: pyrender's 4× MSAA, plus rendering at ``supersample``× resolution and
  box-averaging premultiplied colour and coverage before dividing (alpha-correct).
- **Depth**: distance along the camera's −Z axis to the first surface (glass included) on the
  ray through the pixel centre, float32 ``[H, W]``; **0 where nothing is hit** (pyrender's
  convention, kept). It comes from an extra segmentation pass, which pyrender rasterises
  without multisampling (the depth read back from an MSAA pass is one sample's, off the pixel
  centre), with the principal point shifted so a fine pixel sits on each coarse pixel centre
  (both routes' errors against ray casting: docs/design.md §11).
- Fixed world lights (:data:`LIGHTS`), not a head-light, so shading and highlights are tied to
  the world and move with the viewer.
"""

from __future__ import annotations

import math
import os

if "PYOPENGL_PLATFORM" not in os.environ:
    os.environ["PYOPENGL_PLATFORM"] = "egl"

import numpy as np  # noqa: E402
import pyrender  # noqa: E402
import trimesh  # noqa: E402

from nvsbench.scenes.blender import downsample_premultiplied  # noqa: E402
from nvsbench.scenes.bricks import BrickScene  # noqa: E402
from nvsbench.scenes.cameras import look_at  # noqa: E402
from nvsbench.scenes.machine import gl_strings  # noqa: E402

# Fixed world lights: (position the light shines from, towards the origin; intensity).
# A key light, a weaker fill from the opposite side and a rim light from behind-above.
LIGHTS = (
    ((2.0, -1.5, 3.0), 3.0),
    ((-2.5, 1.0, 1.5), 1.5),
    ((-0.5, 2.5, 2.5), 1.0),
)
AMBIENT = 0.25
# Clipping planes: near is small because the scene box is far from every camera; far covers the
# scene box from the farthest camera (margin added to the camera distance).
Z_NEAR = 0.05
Z_FAR_MARGIN = 4.0
# Any colour: the segmentation pass is used for its depth buffer only.
SEG_COLOUR = (255, 255, 255)
# A pixel whose coverage is below this is background (uint8 rounding of C_w − C_b is 1/255).
MIN_COVERAGE = 0.5 / 255.0


def _material(m, texture: np.ndarray | None = None) -> pyrender.MetallicRoughnessMaterial:
    """A pyrender material; ``texture`` (sRGB ``uint8`` ``[H, W, 3]``) multiplies the base
    colour (pyrender decodes it to linear and mip-maps it)."""
    extra = {}
    if texture is not None:
        extra["baseColorTexture"] = pyrender.Texture(source=texture, source_channels="RGB")
    return pyrender.MetallicRoughnessMaterial(
        baseColorFactor=[float(c) for c in m.base_color],  # floats: ints are misread
        metallicFactor=float(m.metallic),
        roughnessFactor=float(m.roughness),
        alphaMode="BLEND" if m.transparent else "OPAQUE",
        **extra,
    )


class _OrderedNode(pyrender.Node):
    """A node whose hash is its given order: pyrender keeps lights in sets and sums their
    contributions in the sets' iteration order, which for plain nodes follows their memory
    addresses, so the last bit of a pixel's colour changed from process to process. Small
    distinct integer hashes make a set iterate in their order (equality stays identity)."""

    def __init__(self, order: int, **kwargs):
        super().__init__(**kwargs)
        self._order = int(order)

    def __hash__(self) -> int:
        return self._order

    def __eq__(self, other) -> bool:
        return self is other


def _pyrender_scene(scene: BrickScene) -> pyrender.Scene:
    """Two mesh nodes. The opaque one: untextured parts merged into one primitive per material
    (draw calls dominate the render time), printed parts one primitive each (each carries its
    own texture and UVs). The transparent one: each transparent part a primitive, drawn after
    the opaque node, in the scene's order.

    The draw order is the scene's, so the render is the same in every process: pyrender keeps
    mesh nodes in a set (iterated in the order of their memory addresses) and sorts them by
    the distance of their pose to the camera, a tie for parts at the identity pose. With one
    node per kind the set's order no longer matters. It did where surfaces of two opaque
    nodes are coplanar (the first drawn wins the depth test; up to 14/255 on a few edge
    pixels) and where transparent parts overlap. Lights are :class:`_OrderedNode` for the
    same reason (the last bit of a colour)."""
    sc = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[AMBIENT] * 3)
    opaque: dict[str, list] = {}
    primitives, transparent = [], []
    for part in scene.parts:
        if part.material.transparent or part.texture is not None:
            mesh = pyrender.Mesh.from_trimesh(
                part.mesh, material=_material(part.material, part.texture), smooth=False
            )
            (transparent if part.material.transparent else primitives).extend(mesh.primitives)
        else:
            opaque.setdefault(part.material.name, []).append(part)
    for parts in opaque.values():
        mesh = trimesh.util.concatenate([p.mesh for p in parts])
        primitives += pyrender.Mesh.from_trimesh(
            mesh, material=_material(parts[0].material), smooth=False
        ).primitives
    for group in (primitives, transparent):
        if group:
            sc.add(pyrender.Mesh(primitives=group))
    for k, (position, intensity) in enumerate(LIGHTS):
        light = pyrender.DirectionalLight(color=np.ones(3), intensity=intensity)
        sc.add_node(_OrderedNode(k, light=light, matrix=look_at(np.asarray(position))))
    return sc


def render_views(
    scene: BrickScene,
    poses: np.ndarray,
    height: int,
    width: int,
    focal: float,
    supersample: int = 2,
    two_backgrounds: bool | None = None,
    gl_info: dict | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Render every camera of ``poses`` ``[N, 4, 4]`` (camera-to-world, OpenGL convention).

    Returns:
        ``(rgba, depth)``: ``rgba`` ``[N, H, W, 4]`` float32 straight alpha in [0, 1];
        ``depth`` ``[N, H, W]`` float32, distance along −Z, 0 where no surface is hit.

    ``two_backgrounds`` forces (True) or skips (False) the black + white matting render; by
    default it is used exactly when the scene has transparent parts. One ``OffscreenRenderer``
    serves all views and is deleted afterwards; a ``gl_info`` dict is filled with its OpenGL
    context's strings (:func:`~nvsbench.scenes.machine.gl_strings`: the Mesa version).
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses must be [N, 4, 4], got {poses.shape}")
    if supersample < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    s = int(supersample)
    hh, ww = height * s, width * s
    sc = _pyrender_scene(scene)
    # Python floats, not np.linalg.norm: one far plane (and so one depth linearisation) on
    # every CPU for the same poses.
    far = max(math.sqrt(x * x + y * y + z * z) for x, y, z in poses[:, :3, 3].tolist())
    far += Z_FAR_MARGIN
    cx, cy = 0.5 * ww, 0.5 * hh
    depth_shift = 0.0 if s % 2 else 0.5  # odd factors already have a fine pixel at the centre
    cam = pyrender.IntrinsicsCamera(
        fx=focal * s, fy=focal * s, cx=cx, cy=cy, znear=Z_NEAR, zfar=far
    )
    cam_node = sc.add(cam, pose=np.eye(4))
    seg_map = {node: SEG_COLOUR for node in sc.mesh_nodes}
    renderer = pyrender.OffscreenRenderer(ww, hh)
    rgba = np.empty((len(poses), height, width, 4), dtype=np.float32)
    depth = np.empty((len(poses), height, width), dtype=np.float32)
    flags = pyrender.RenderFlags.RGBA
    if two_backgrounds is None:
        two_backgrounds = scene.has_transparency
    try:
        for k, pose in enumerate(poses):
            sc.set_pose(cam_node, pose)
            sc.bg_color = np.array([0.0, 0.0, 0.0, 0.0])
            on_black, _ = renderer.render(sc, flags=flags)
            premult = on_black[..., :3].astype(np.float32) / 255.0
            if two_backgrounds:
                sc.bg_color = np.array([1.0, 1.0, 1.0, 0.0])
                on_white, _ = renderer.render(sc, flags=flags)
                shows_through = (on_white[..., :3].astype(np.float32) / 255.0 - premult).mean(-1)
                coverage = np.clip(1.0 - shows_through, 0.0, 1.0)
            else:  # opaque surfaces only: the MSAA-resolved alpha channel is the coverage
                coverage = on_black[..., 3].astype(np.float32) / 255.0
            coverage[coverage < MIN_COVERAGE] = 0.0
            hi = np.concatenate([premult * (coverage[..., None] > 0), coverage[..., None]], -1)
            rgba[k] = straight_from_premultiplied(downsample_premultiplied(hi, s))
            # Depth from a segmentation pass: it rasterises without multisampling, so each
            # (sub-)pixel's depth is taken at its centre rather than at one MSAA sample.
            # Its principal point is shifted by half a fine pixel so that fine pixel
            # (s*i + s//2) is centred on coarse pixel i's centre: the depth of a pixel is then
            # that of the ray through its centre, as scenes.cameras.generate_rays casts it.
            cam.cx, cam.cy = cx + depth_shift, cy + depth_shift
            _, d = renderer.render(sc, flags=pyrender.RenderFlags.SEG, seg_node_map=seg_map)
            cam.cx, cam.cy = cx, cy
            depth[k] = np.asarray(d, dtype=np.float32)[s // 2 :: s, s // 2 :: s]
        if gl_info is not None:
            gl_info.update(gl_strings() or {})
    finally:
        renderer.delete()
    return rgba, depth


def straight_from_premultiplied(premult: np.ndarray) -> np.ndarray:
    """``[..., 4]`` premultiplied RGBA → straight alpha (rgb / a where a > 0, else 0)."""
    a = premult[..., 3:4]
    rgb = np.where(a > 0, premult[..., :3] / np.maximum(a, np.finfo(np.float32).tiny), 0.0)
    return np.concatenate([np.clip(rgb, 0.0, 1.0), a], axis=-1).astype(np.float32)
