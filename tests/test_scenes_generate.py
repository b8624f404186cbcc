"""Dataset generation: cameras, cache keyed by config and verified, atomic output, the CLI."""

import json
import math
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from conftest import TINY_SCENE, scene_config

from nvsbench.scenes import cameras
from nvsbench.scenes import generate as G
from nvsbench.scenes.blender import METADATA_FILE, load_blender, verify_dataset
from nvsbench.scenes.bricks import SCENE_AABB
from nvsbench.scenes.cameras import generate_rays
from nvsbench.scenes.generate import (
    GENERATOR_VERSION,
    cached_dataset_dir,
    camera_poses,
    config_hash,
    digest_note,
    generate_dataset,
    load_scene,
    resolve_config,
)
from nvsbench.scenes.machine import cpu_vector_extensions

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
        # the machine that generated it: the OpenGL renderer (Mesa llvmpipe names its version)
        gen = ds.metadata["generated_on"]
        assert set(gen) == {"opengl", "numpy_simd", "cpu_vector_extensions"}
        assert gen["opengl"]["renderer"] and gen["opengl"]["version"]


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
    assert config_hash({**base, "expected_digest": {h: "ab" * 32}}) == h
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


# --- One generation on every machine ---------------------------------------------------------

# The math the poses and intrinsics come from that another CPU may round differently: libm's
# trig (it has CPU-dependent code paths) and, standing in for NumPy's SIMD and BLAS kernels,
# every entry of the poses before they are rounded.
NOISY_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2")


def _pose_noise(monkeypatch, direction: float) -> None:
    """One ulp towards ``direction`` on every trig result of scenes/cameras.py and
    scenes/generate.py and on every entry of the unrounded poses."""

    def nudged(f):
        return lambda *a: math.nextafter(f(*a), direction)

    noisy = types.SimpleNamespace(**{n: getattr(math, n) for n in dir(math) if n[0] != "_"})
    for name in NOISY_MATH:
        setattr(noisy, name, nudged(getattr(math, name)))
    monkeypatch.setattr(cameras, "math", noisy)
    monkeypatch.setattr(G, "math", noisy)
    for name in ("hemisphere_poses", "orbit_poses"):
        f = getattr(G, name)
        monkeypatch.setattr(G, name, lambda *a, f=f, **k: np.nextafter(f(*a, **k), direction))


def test_an_ulp_of_noise_in_the_pose_math_changes_no_written_file(tmp_path, monkeypatch):
    """Poses and intrinsics are rounded (cameras.POSE_DECIMALS) before they are rendered and
    written, so an ulp more or less in that math leaves every file of the dataset byte-identical
    (transforms_*.json, images, depth, mesh); without the rounding the same noise reaches
    transforms_*.json, so the noise is real and the check can fail."""
    cfg = scene_config("lego_brick", resolution=16, n_train=4, n_val=1, n_test=2)

    def files(out: str) -> dict:
        generate_dataset(cfg, tmp_path / out)
        return json.loads((tmp_path / out / METADATA_FILE).read_text())["files"]

    clean = files("clean")
    for label, direction in (("up", math.inf), ("down", -math.inf)):
        with monkeypatch.context() as mp:
            _pose_noise(mp, direction)
            noisy = files(label)
        differ = sorted(f for f in clean if clean[f] != noisy.get(f))
        assert noisy.keys() == clean.keys() and not differ, f"noise {label} changed {differ}"

    def unrounded(values, decimals=0):
        return np.asarray(values, dtype=np.float64)

    monkeypatch.setattr(G, "round_fixed", unrounded)
    raw = files("raw")
    _pose_noise(monkeypatch, math.inf)
    raw_noisy = files("raw_noisy")
    transforms = [f for f in raw if f.startswith("transforms_")]
    assert len(transforms) == 3
    assert all(raw[f] != raw_noisy[f] for f in transforms)


def test_round_fixed_is_decimal_rounding_without_negative_zero():
    got = cameras.round_fixed([[0.1234567894999, -1e-12], [2.0000000005001, -0.0]])
    np.testing.assert_array_equal(got, [[0.123456789, 0.0], [2.000000001, 0.0]])
    assert not np.signbit(got).any()
    poses = camera_poses(resolve_config(scene_config("lego_truck")))
    for p in poses.values():  # what is written is what rounding gives: a fixed point
        np.testing.assert_array_equal(cameras.round_fixed(p), p)


def test_digest_note_names_both_digests_only_when_they_differ():
    files = {"a.png": "1" * 64, "transforms_test.json": "2" * 64}
    meta = {"files": files, "config_hash": "4eec138aec7b"}
    got = G.files_digest(meta)
    cfg = {"name": "lego_truck", "expected_digest": {"4eec138aec7b": got}}
    assert digest_note(cfg, meta) is None
    assert digest_note({**cfg, "expected_digest": {"4eec138aec7b": got[:12]}}, meta) is None
    assert digest_note({"name": "lego_truck"}, meta) is None  # the config names none
    other = {"4eec138aec7b": "f" * 64}
    assert digest_note({**cfg, "expected_digest": other}, {**meta, "config_hash": "0" * 12}) is None
    line = digest_note({**cfg, "expected_digest": other}, meta)
    assert line == (
        f"this machine generated lego_truck digest {got[:12]}, the config names ffffffffffff "
        "(docs/usage.md: datasets across machines)"
    )


def test_scene_configs_expect_their_own_generation():
    """Each expected digest is keyed by the config hash that config generates today: a new
    generator version must come with the digests of its generation."""
    for name in ("lego_truck", "lego_city"):
        cfg = scene_config(name)
        assert list(cfg["expected_digest"]) == [config_hash(resolve_config(cfg))]
        (digest,) = cfg["expected_digest"].values()
        assert len(digest) == 64 and int(digest, 16) >= 0


def test_nvs_scene_says_when_this_machine_generates_another_digest(tmp_path, capsys):
    from omegaconf import OmegaConf

    from nvsbench.scenes.cli import run

    scene = resolve_config(scene_config("lego_brick", **MICRO))
    scene["expected_digest"] = {config_hash(scene): "0" * 64}
    run(OmegaConf.create({"scene": scene, "out": str(tmp_path / "a"), "overwrite": False}))
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and lines[1].startswith("nvs-scene: this machine generated lego_brick")
    assert "the config names 000000000000 (docs/usage.md: datasets across machines)" in lines[1]
    digest = G.files_digest(json.loads((tmp_path / "a" / METADATA_FILE).read_text()))
    scene["expected_digest"] = {config_hash(scene): digest}
    run(OmegaConf.create({"scene": scene, "out": str(tmp_path / "b"), "overwrite": False}))
    assert len(capsys.readouterr().out.splitlines()) == 1  # the same digest: nothing to say


def test_cpu_vector_extensions_from_cpuinfo(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx2 fma avx512f lm ssse3\n")
    assert cpu_vector_extensions(info) == ["avx2", "avx512f", "fma", "sse2", "ssse3"]
    info.write_text("processor\t: 0\nFeatures\t: fp asimd sve\n")  # Arm
    assert cpu_vector_extensions(info) == ["asimd", "sve"]
    assert cpu_vector_extensions(tmp_path / "missing") is None
