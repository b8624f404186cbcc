"""Dataset generation: cameras, cache keyed by config and verified, atomic output, the CLI."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from conftest import TINY_SCENE, scene_config

from nvsbench.scenes.blender import METADATA_FILE, load_blender, verify_dataset
from nvsbench.scenes.bricks import SCENE_AABB
from nvsbench.scenes.cameras import generate_rays
from nvsbench.scenes.generate import (
    GENERATOR_VERSION,
    cached_dataset_dir,
    camera_poses,
    config_hash,
    generate_dataset,
    load_scene,
    resolve_config,
)

REPO = Path(__file__).resolve().parent.parent
MICRO = {"resolution": 16, "n_train": 2, "n_val": 1, "n_test": 1}


def test_fixtures(lego_brick_32, lego_truck_32):
    for ds, name in ((lego_brick_32, "lego_brick"), (lego_truck_32, "lego_truck")):
        assert ds.root.name.startswith(f"{name}-")
        np.testing.assert_array_equal(ds.aabb, SCENE_AABB)
        n = {"train": 8, "val": 2, "test": 2}
        for split, count in n.items():
            sp = ds.split(split)
            assert sp.images.shape == (count, 32, 32, 4) and sp.images.dtype == np.float32
            assert sp.poses.shape == (count, 4, 4)
            assert sp.depths.shape == (count, 32, 32)
            assert 0.05 < sp.images[..., 3].mean() < 0.6  # the object is in view, not cropped
            border = np.concatenate(
                [sp.images[:, 0], sp.images[:, -1], sp.images[:, :, 0], sp.images[:, :, -1]], axis=1
            )
            assert border[..., 3].max() == 0.0
        assert (ds.root / "mesh.ply").is_file()
        assert ds.metadata["generator_version"] == GENERATOR_VERSION
        assert ds.metadata["config"]["resolution"] == 32


def test_saved_depth_poses_and_mesh_agree(lego_truck_32):
    """What a dataset stores (poses in the JSON, focal from camera_angle_x, depth .npy files,
    mesh.ply) is one consistent world: back-projected depth lands on the saved mesh."""
    mesh = trimesh.load(lego_truck_32.root / "mesh.ply", force="mesh")
    sp = lego_truck_32.split("train")
    o, d = generate_rays(
        torch.as_tensor(sp.poses), sp.height, sp.width, sp.focal, dtype=torch.float64
    )
    o, d = o.numpy(), d.numpy()
    cos = np.einsum("nhwc,nc->nhw", d, -sp.poses[:, :3, 2].astype(np.float64))
    hit = sp.depths > 0
    pts = (o + (sp.depths / cos)[..., None] * d)[hit]
    _, dist, _ = trimesh.proximity.closest_point(mesh, pts)
    assert hit.sum() > 500
    assert dist.max() < 2e-3  # float32 storage of poses and depth


def test_camera_poses():
    cfg = resolve_config(scene_config("lego_truck", n_train=50, n_val=5, n_test=8))
    poses = camera_poses(cfg)
    assert {k: len(v) for k, v in poses.items()} == {"train": 50, "val": 5, "test": 8}
    for split in ("train", "val"):
        c = poses[split][:, :3, 3]
        np.testing.assert_allclose(np.linalg.norm(c, axis=1), cfg["radius"])
        el = np.degrees(np.arcsin(c[:, 2] / cfg["radius"]))
        assert (el >= cfg["min_elevation_deg"] - 1e-9).all()
        assert (el <= cfg["max_elevation_deg"] + 1e-9).all()
    c = poses["test"][:, :3, 3]
    np.testing.assert_allclose(c[:, 2], cfg["radius"] * math.sin(math.radians(30.0)))
    # Independent, seeded streams: val is not a prefix of train; same seed, same poses.
    assert not np.allclose(poses["train"][:5], poses["val"])
    np.testing.assert_array_equal(camera_poses(cfg)["train"], poses["train"])
    other = camera_poses({**cfg, "seed": 1})["train"]
    assert not np.allclose(other, poses["train"])


def test_config_hash_keys_pixels_only():
    base = resolve_config(scene_config("lego_brick"))
    h = config_hash(base)
    assert len(h) == 12
    assert config_hash({**base, "downscale": 2}) == h
    assert config_hash({**base, "resolution": 128}) != h
    assert config_hash({**base, "seed": 1}) != h


def test_unknown_scene_name_lists_choices(tmp_path):
    with pytest.raises(
        KeyError,
        match=r"unknown scene name 'lego_spaceship'.*lego_brick.*"
        r"lego_glass.*lego_truck",
    ):
        load_scene({"name": "lego_spaceship", "kind": "generated"}, tmp_path)
    with pytest.raises(ValueError, match=r"scene kind 'mesh' unknown.*generated.*blender"):
        load_scene({"name": "lego_brick", "kind": "mesh"}, tmp_path)
    with pytest.raises(ValueError, match="needs 'path'"):
        load_scene({"name": "blender", "kind": "blender", "path": None}, tmp_path)


def test_cache_reuse_and_repair(tmp_path):
    cfg = scene_config("lego_brick", **MICRO)
    root = cached_dataset_dir(cfg, tmp_path)
    assert root.name == f"lego_brick-{config_hash(resolve_config(cfg))}"
    meta_mtime = (root / METADATA_FILE).stat().st_mtime_ns
    assert cached_dataset_dir(cfg, tmp_path) == root
    assert (root / METADATA_FILE).stat().st_mtime_ns == meta_mtime  # reused, not regenerated
    good = (root / "train" / "r_0.png").read_bytes()
    (root / "train" / "r_0.png").write_bytes(b"corrupt")
    assert not verify_dataset(root)[0]
    ds = load_scene(cfg, tmp_path)  # detects the corruption and regenerates
    assert ds.root == root and verify_dataset(root)[0]
    assert (root / "train" / "r_0.png").read_bytes() == good  # deterministic rendering
    # Nothing temporary is left behind.
    assert sorted(p.name for p in tmp_path.iterdir()) == [root.name]


def test_generate_dataset_is_atomic_and_refuses_non_empty(tmp_path):
    out = tmp_path / "ds"
    stats = generate_dataset(scene_config("lego_glass", **MICRO), out)
    assert stats["n_views"] == 4
    meta = json.loads((out / METADATA_FILE).read_text())
    assert meta["scene"] == "lego_glass" and meta["aabb"] == SCENE_AABB.tolist()
    assert set(meta["files"]) >= {
        "transforms_train.json",
        "train/r_0.png",
        "train/r_0_depth.npy",
        "mesh.ply",
    }
    assert oct(out.stat().st_mode & 0o777) == oct(0o755)
    with pytest.raises(FileExistsError, match="not empty"):
        generate_dataset(scene_config("lego_glass", **MICRO), out)
    generate_dataset(scene_config("lego_glass", **MICRO, seed=3), out, overwrite=True)
    assert json.loads((out / METADATA_FILE).read_text())["config"]["seed"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_kind_blender_loads_path_with_downscale(tmp_path):
    generate_dataset(scene_config("lego_brick", **MICRO), tmp_path / "ds")
    cfg = {**scene_config("blender"), "path": str(tmp_path / "ds"), "downscale": 2}
    ds = load_scene(cfg, tmp_path / "cache")
    assert ds.split("train").images.shape == (2, 8, 8, 4)
    assert ds.split("train").focal == pytest.approx(
        load_blender(tmp_path / "ds").split("train").focal / 2
    )
    assert not (tmp_path / "cache").exists()


def test_cli_writes_dataset_and_nothing_else(tmp_path):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    out = tmp_path / "out"
    overrides = [f"scene.{k}={v}" for k, v in MICRO.items()]
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    # Called the way the console script calls it (not as __main__), which is how Hydra's
    # config_path resolution differs from `python -m`.
    argv = ["nvs-scene", "scene=lego_brick", f"out={out}", *overrides]
    code = f"import sys; from scenes.cli import main; sys.argv = {argv!r}; main()"
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert "lego_brick 16x16, 4 views" in r.stdout
    assert list(cwd.iterdir()) == []  # Hydra wrote nothing into the working directory
    ds = load_blender(out)
    assert ds.split("train").images.shape == (2, 16, 16, 4)
    assert verify_dataset(out)[0]


def test_scene_configs_are_plain_and_complete():
    for name in ("lego_brick", "lego_truck", "lego_glass"):
        cfg = scene_config(name)
        assert cfg["name"] == name and cfg["kind"] == "generated"
        assert {**TINY_SCENE, **cfg}.keys() >= {
            "resolution",
            "n_train",
            "n_val",
            "n_test",
            "radius",
            "fov_deg",
            "seed",
        }
        assert (cfg["resolution"], cfg["n_train"], cfg["n_val"], cfg["n_test"]) == (64, 100, 10, 25)
        assert "_target_" not in cfg
    assert scene_config("blender")["kind"] == "blender"


def test_generation_in_two_processes_gives_identical_files(tmp_path):
    """lego_truck generated twice, each in a process of its own (pyrender's draw order once
    depended on memory addresses): every file's sha256 is the same; a failure names the files."""
    from nvsbench.bench.records.results import files_digest

    small = {"resolution": 32, "n_train": 12, "n_val": 2, "n_test": 4}
    env = dict(os.environ, OMP_NUM_THREADS="1")
    metas = []
    for run in ("a", "b"):
        out = tmp_path / run
        args = ["scene=lego_truck", f"out={out}", *(f"scene.{k}={v}" for k, v in small.items())]
        r = subprocess.run(
            [str(Path(sys.executable).parent / "nvs-scene"), *args],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr[-2000:]
        metas.append(json.loads((out / METADATA_FILE).read_text()))
    a, b = (m["files"] for m in metas)
    assert len(a) == 2 * (12 + 2 + 4) + 1 + 3  # a PNG and a depth .npy per view, mesh, transforms
    differ = sorted(f for f in set(a) | set(b) if a.get(f) != b.get(f))
    assert not differ, f"{len(differ)} files differ between generations: {differ}"
    assert files_digest(metas[0]) == files_digest(metas[1])
