"""Generate Blender-format datasets from the brick scenes, with a verified on-disk cache.

A scene config (``configs/scene/*.yaml``) is a plain mapping::

    name: lego_truck      # a key of scenes.bricks.SCENES (kind: generated)
    kind: generated       # generated | blender
    resolution: 64        # square images, pixels
    n_train: 100          # random poses on the upper hemisphere (seeded)
    n_val: 10             # random poses, an independent seeded stream
    n_test: 25            # an orbit at test_elevation_deg
    radius: 4.0           # camera distance from the origin
    fov_deg: 40.0         # horizontal field of view
    test_elevation_deg: 30.0
    min_elevation_deg: 5.0
    max_elevation_deg: 85.0
    supersample: 2        # render at this factor and area-average (anti-aliasing)
    seed: 0
    path: null            # kind: blender -> the dataset folder
    downscale: 1          # applied when loading (both kinds)

Generated datasets are cached in ``<cache_dir>/<name>-<hash12>/`` where the hash covers every
field that changes the rendered pixels plus :data:`GENERATOR_VERSION`; a cached folder is
verified (file list and sha256 in ``nvs_meta.json``) before reuse and regenerated when corrupt.
A dataset is written into a temporary sibling folder and renamed into place, so a
half-written dataset is never seen under its final name.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from nvsbench.scenes.blender import (
    MESH_FILE,
    METADATA_FILE,
    BlenderDataset,
    files_digest,
    load_blender,
    verify_dataset,
    write_metadata,
    write_split,
)
from nvsbench.scenes.bricks import SCENE_AABB, SCENES, build_scene
from nvsbench.scenes.cameras import focal_from_fov, hemisphere_poses, orbit_poses, round_fixed
from nvsbench.scenes.machine import generation_machine

# Bump when a change to the scenes, lights or renderer changes generated pixels: it is part of
# the cache key and of every dataset's metadata. 4: poses and intrinsics rounded to
# cameras.POSE_DECIMALS places (one transforms_*.json on every CPU).
GENERATOR_VERSION = "4"
KINDS = ("generated", "blender")
DEFAULTS = {
    "kind": "generated",
    "resolution": 64,
    "n_train": 100,
    "n_val": 10,
    "n_test": 25,
    "radius": 4.0,
    "fov_deg": 40.0,
    "test_elevation_deg": 30.0,
    "min_elevation_deg": 5.0,
    "max_elevation_deg": 85.0,
    "supersample": 2,
    "seed": 0,
    "path": None,
    "downscale": 1,
}
# Fields that do not change generated files (loading options, the digest a config expects)
# stay out of the cache key.
NOT_HASHED = ("path", "downscale", "kind", "expected_digest")
# Permissions of a finished dataset folder (readable by everyone, like the files inside).
DATASET_DIR_MODE = 0o755
# Seed-stream offsets so train and val poses are independent draws from one seed.
TRAIN_STREAM, VAL_STREAM = 0, 1


def resolve_config(scene_cfg: Mapping) -> dict:
    """Plain dict with defaults filled in; unknown names and kinds are clear errors."""
    cfg = dict(DEFAULTS)
    cfg.update({k: (v if not hasattr(v, "items") else dict(v)) for k, v in scene_cfg.items()})
    if cfg["kind"] not in KINDS:
        raise ValueError(f"scene kind {cfg['kind']!r} unknown; choose one of {list(KINDS)}")
    if cfg["kind"] == "generated" and cfg.get("name") not in SCENES:
        raise KeyError(
            f"unknown scene name {cfg.get('name')!r}; available scenes: {sorted(SCENES)}"
        )
    return cfg


def config_hash(cfg: Mapping) -> str:
    """12 hex digits of sha256 over the pixel-affecting config fields and the generator version."""
    key = {k: v for k, v in sorted(cfg.items()) if k not in NOT_HASHED}
    key["generator_version"] = GENERATOR_VERSION
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]


def digest_note(scene_cfg: Mapping, meta: Mapping | None) -> str | None:
    """One line when a generated dataset's digest is not the one its scene config expects.

    ``scene_cfg["expected_digest"]`` maps a dataset config hash (:func:`config_hash`) to the
    digest (``files_sha256``, or a prefix of it) that generation has; ``meta`` is the dataset's
    ``nvs_meta.json``. None when they agree, or the config names no digest for this config hash
    (an override, another generator version). Which files differ needs the reference's file
    list: ``nvs-report compare`` names them from two records."""
    expected = dict(scene_cfg.get("expected_digest") or {})
    got = files_digest(meta)
    want = str(expected.get(str((meta or {}).get("config_hash")), "")).lower()
    if not want or got is None or got.startswith(want):
        return None
    return (
        f"this machine generated {scene_cfg.get('name')} digest {got[:12]}, the config names "
        f"{want[:12]} (docs/usage.md: datasets across machines)"
    )


def read_metadata(root) -> dict | None:
    """A dataset folder's ``nvs_meta.json``, or None where it has none."""
    p = Path(root) / METADATA_FILE
    return json.loads(p.read_text()) if p.is_file() else None


def camera_poses(cfg: Mapping) -> dict[str, np.ndarray]:
    """``split -> [N, 4, 4]``: seeded hemisphere poses for train / val, an orbit for test.

    Rounded to :data:`~nvsbench.scenes.cameras.POSE_DECIMALS` places, so the renderer and
    ``transforms_*.json`` get the same values on every CPU (docs/design.md §12).
    """
    out = {}
    for split, stream in (("train", TRAIN_STREAM), ("val", VAL_STREAM)):
        rng = np.random.default_rng([int(cfg["seed"]), stream])
        out[split] = (
            hemisphere_poses(
                int(cfg[f"n_{split}"]),
                float(cfg["radius"]),
                rng,
                float(cfg["min_elevation_deg"]),
                float(cfg["max_elevation_deg"]),
            )
            if int(cfg[f"n_{split}"]) > 0
            else np.zeros((0, 4, 4))
        )
    out["test"] = orbit_poses(
        int(cfg["n_test"]), float(cfg["radius"]), float(cfg["test_elevation_deg"])
    )
    return {split: round_fixed(p) for split, p in out.items()}


def camera_intrinsics(cfg: Mapping) -> tuple[float, float]:
    """``(camera_angle_x, focal)`` of a generated scene, radians and pixels, both rounded like
    the poses: the angle is written, the focal (from ``tan``, a libm call) is rendered with."""
    angle = float(round_fixed(math.radians(float(cfg["fov_deg"]))))
    return angle, float(round_fixed(focal_from_fov(int(cfg["resolution"]), angle)))


def _write_dataset(cfg: dict, root: Path) -> dict:
    """Render and write every split of a generated scene into ``root`` (which must exist)."""
    from nvsbench.scenes.render import render_views  # imports pyrender (EGL) only when rendering

    t0 = time.perf_counter()
    scene = build_scene(cfg["name"])
    res = int(cfg["resolution"])
    angle, focal = camera_intrinsics(cfg)
    poses = camera_poses(cfg)
    # One renderer for the whole dataset: all splits' cameras in one call.
    names = [k for k, p in poses.items() if len(p)]
    all_poses = np.concatenate([poses[k] for k in names])
    gl: dict = {}
    rgba, depth = render_views(
        scene, all_poses, res, res, focal, int(cfg["supersample"]), gl_info=gl
    )
    files: list[str] = []
    start = 0
    for split in names:
        n = len(poses[split])
        sl = slice(start, start + n)
        files += write_split(root, split, rgba[sl], poses[split], angle, depth[sl])
        start += n
    n_views = start
    scene.combined_mesh().export(root / MESH_FILE)
    files.append(MESH_FILE)
    meta = {
        "scene": cfg["name"],
        "config": cfg,
        "config_hash": config_hash(cfg),
        "aabb": SCENE_AABB.tolist(),
        "object_bounds": scene.bounds.tolist(),
        "generator": "nvsbench.scenes",
        "generator_version": GENERATOR_VERSION,
        "depth": "float32 [H, W] per view, distance along the camera's -Z axis, 0 = no hit",
        "alpha": "straight (unassociated); composite = rgb*a + (1-a)",
        "n_views": n_views,
        # what can make another machine's generation differ (docs/usage.md: datasets across
        # machines); nvs_meta.json is not among the files the dataset digest covers
        "generated_on": generation_machine(gl or None),
    }
    write_metadata(root, meta, files)
    return {"seconds": time.perf_counter() - t0, "n_views": n_views}


def _make_tmp_dir(parent: Path, prefix: str) -> Path:
    """A fresh folder beside the final one (same file system, so the rename is atomic), with
    ordinary permissions (``mkdtemp`` makes it owner-only)."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
    os.chmod(tmp, DATASET_DIR_MODE)
    return tmp


def _rename_into_place(tmp: Path, final: Path) -> bool:
    """Atomically move ``tmp`` to ``final``; False when ``final`` already exists (not empty)."""
    try:
        os.rename(tmp, final)
        return True
    except OSError:
        return False


def generate_dataset(scene_cfg: Mapping, out_dir, overwrite: bool = False) -> dict:
    """Generate a dataset into ``out_dir`` (atomically). Returns ``{"seconds", "n_views"}``.

    ``out_dir`` may not exist or be empty; a non-empty folder is replaced only with
    ``overwrite=True``.
    """
    cfg = resolve_config(scene_cfg)
    if cfg["kind"] != "generated":
        raise ValueError(f"generate_dataset needs kind: generated, got {cfg['kind']!r}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"output {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"output folder {out} is not empty; pass overwrite=True to replace")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = _make_tmp_dir(out.parent, f".{out.name}.tmp-")
    try:
        stats = _write_dataset(cfg, tmp)
        if out.is_dir():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.rename(out, old / "d")
            shutil.rmtree(old, ignore_errors=True)
        if not _rename_into_place(tmp, out):
            raise FileExistsError(f"output folder {out} appeared while generating")
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return stats


def cached_dataset_dir(scene_cfg: Mapping, cache_dir) -> Path:
    """The cache folder of a generated scene, generated (or repaired) when needed."""
    cfg = resolve_config(scene_cfg)
    cache = Path(cache_dir)
    final = cache / f"{cfg['name']}-{config_hash(cfg)}"
    if final.is_dir():
        ok, _reason = verify_dataset(final)
        if ok:
            return final
        # Corrupt or half-deleted: move it aside (atomic) and regenerate.
        cache.mkdir(parents=True, exist_ok=True)
        trash = Path(tempfile.mkdtemp(prefix=f".{final.name}.bad-", dir=cache))
        try:
            os.rename(final, trash / "d")
        except OSError:
            pass  # someone else moved or replaced it
        shutil.rmtree(trash, ignore_errors=True)
    cache.mkdir(parents=True, exist_ok=True)
    tmp = _make_tmp_dir(cache, f".{final.name}.tmp-")
    try:
        _write_dataset(cfg, tmp)
        if not _rename_into_place(tmp, final):
            # Another process finished first; use its copy if it verifies.
            ok, reason = verify_dataset(final)
            if not ok:
                raise RuntimeError(f"cache folder {final} exists but is invalid: {reason}")
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def load_scene(scene_cfg: Mapping, cache_dir) -> BlenderDataset:
    """A scene config → its dataset.

    ``kind: generated`` generates (or reuses a verified cache under ``cache_dir``) and loads;
    ``kind: blender`` loads ``path``. Both honour ``downscale``.
    """
    cfg = resolve_config(scene_cfg)
    downscale = int(cfg["downscale"])
    if cfg["kind"] == "blender":
        if not cfg.get("path"):
            raise ValueError(
                "scene kind 'blender' needs 'path' (the dataset folder), e.g. "
                "scene=blender scene.path=/data/nerf_synthetic/lego"
            )
        return load_blender(Path(os.path.expanduser(str(cfg["path"]))), downscale=downscale)
    return load_blender(cached_dataset_dir(cfg, cache_dir), downscale=downscale)
