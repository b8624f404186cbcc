"""Blender-format I/O: round trip, hand-made NeRF-synthetic folders, clear errors."""

import json
import math
import os

import numpy as np
import pytest
from PIL import Image

from nvsbench.scenes.blender import (
    DEFAULT_NERF_SYNTHETIC_AABB,
    DatasetError,
    downsample_straight,
    load_blender,
    read_split,
    verify_dataset,
    write_metadata,
    write_split,
)
from nvsbench.scenes.cameras import focal_from_fov, look_at, sphere_point

ANGLE = 0.6911112070083618  # NeRF-synthetic lego's camera_angle_x


def _poses(n):
    return np.stack([look_at(sphere_point(4.0, 0.7 * k, 0.3)) for k in range(n)])


def _rgba(n, h=6, w=8, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(n, h, w, 4), dtype=np.uint8)


def _write_nerf_folder(root, splits=("train", "test"), n=2, h=6, w=8, file_paths=None):
    """A NeRF-synthetic-style folder written by hand (not with write_split)."""
    for s in splits:
        (root / s).mkdir(parents=True, exist_ok=True)
        frames = []
        for i in range(n):
            fp = file_paths[i] if file_paths else f"./{s}/r_{i}"
            name = fp[2:] if fp.startswith("./") else fp
            if not name.endswith(".png"):
                name += ".png"
            Image.fromarray(_rgba(1, h, w, seed=i)[0], "RGBA").save(root / name.replace("SPLIT", s))
            frames.append(
                {
                    "file_path": fp.replace("SPLIT", s),
                    "rotation": 0.0125,
                    "transform_matrix": _poses(n)[i].tolist(),
                }
            )
        (root / f"transforms_{s}.json").write_text(
            json.dumps({"camera_angle_x": ANGLE, "frames": frames})
        )


def _edit_frames(root, split, fn):
    p = root / f"transforms_{split}.json"
    doc = json.loads(p.read_text())
    fn(doc["frames"])
    p.write_text(json.dumps(doc))


def test_round_trip(tmp_path):
    rgba, poses = _rgba(3), _poses(3)
    depth = np.random.default_rng(1).uniform(1, 5, size=(3, 6, 8)).astype(np.float32)
    files = write_split(tmp_path, "train", rgba, poses, ANGLE, depth)
    files += write_split(tmp_path, "test", rgba[:2], poses[:2], ANGLE)
    aabb = [[-1.0, -1.0, -0.5], [1.0, 1.0, 0.5]]
    write_metadata(tmp_path, {"scene": "x", "aabb": aabb}, files)
    assert verify_dataset(tmp_path) == (True, "ok")
    ds = load_blender(tmp_path)
    assert ds.available_splits == ("train", "test")
    tr = ds.split("train")
    np.testing.assert_array_equal(tr.images, rgba.astype(np.float32) / 255)
    np.testing.assert_allclose(tr.poses, poses, atol=1e-7)
    np.testing.assert_array_equal(tr.depths, depth)
    assert tr.focal == pytest.approx(focal_from_fov(8, ANGLE))
    assert tr.camera_angle_x == pytest.approx(ANGLE)
    assert (tr.height, tr.width) == (6, 8)
    assert tr.file_paths == ["./train/r_0", "./train/r_1", "./train/r_2"]
    assert ds.split("test").depths is None
    np.testing.assert_array_equal(ds.aabb, aabb)
    assert ds.metadata["scene"] == "x"
    assert set(ds.splits) == {"train", "test"} and ds.splits["test"].images.shape[0] == 2


def test_hand_made_nerf_synthetic_folder(tmp_path):
    # file_path with "./", without it, and with an explicit extension.
    _write_nerf_folder(tmp_path, n=3, file_paths=["./SPLIT/r_0", "SPLIT/r_1", "./SPLIT/r_2.png"])
    ds = load_blender(tmp_path)
    assert ds.available_splits == ("train", "test")
    np.testing.assert_array_equal(ds.aabb, DEFAULT_NERF_SYNTHETIC_AABB)
    assert ds.metadata == {}
    te = ds.split("test")
    assert te.images.shape == (3, 6, 8, 4) and te.images.dtype == np.float32
    assert te.poses.shape == (3, 4, 4) and te.poses.dtype == np.float32
    np.testing.assert_array_equal(te.images[1], _rgba(1, seed=1)[0] / np.float32(255))
    with pytest.raises(KeyError, match=r"no split 'val'.*available splits: \['train', 'test'\]"):
        ds.split("val")


def test_rgb_images_are_opaque(tmp_path):
    _write_nerf_folder(tmp_path, splits=("train",), n=1)
    Image.fromarray(_rgba(1)[0][..., :3], "RGB").save(tmp_path / "train" / "r_0.png")
    img = load_blender(tmp_path).split("train").images[0]
    assert (img[..., 3] == 1.0).all()
    np.testing.assert_array_equal(img[..., :3], _rgba(1)[0][..., :3] / np.float32(255))


def test_downscale_averages_premultiplied_colour(tmp_path):
    img = np.zeros((1, 4, 4, 4), dtype=np.uint8)
    img[0, :2, :2] = [255, 0, 0, 255]  # top-left 2x2 block: half opaque red, half empty
    img[0, 0, 1] = [0, 0, 0, 0]
    img[0, 1, 1] = [0, 0, 0, 0]
    write_split(tmp_path, "train", img, _poses(1), ANGLE)
    full = load_blender(tmp_path).split("train")
    half = load_blender(tmp_path, downscale=2).split("train")
    assert (half.height, half.width) == (2, 2)
    assert half.focal == pytest.approx(full.focal / 2)
    # Premultiplied averaging: straight colour stays pure red, alpha is the coverage.
    np.testing.assert_allclose(half.images[0, 0, 0], [1.0, 0.0, 0.0, 0.5])
    np.testing.assert_allclose(half.images[0, 1, 1], [0.0, 0.0, 0.0, 0.0])
    # Naive straight averaging would have darkened it to 0.5 red.
    np.testing.assert_allclose(downsample_straight(full.images[0], 2)[0, 0], [1, 0, 0, 0.5])
    naive = full.images[0, :2, :2].mean(axis=(0, 1))
    assert naive[0] == pytest.approx(0.5)
    with pytest.raises(DatasetError, match="not divisible by downscale=3"):
        load_blender(tmp_path, downscale=3).split("train")


def test_missing_image_names_the_path(tmp_path):
    _write_nerf_folder(tmp_path)
    os.remove(tmp_path / "test" / "r_1.png")
    with pytest.raises(
        DatasetError,
        match=r"transforms_test.json frame 1: image file not found: "
        r".*test[/\\]r_1\.png",
    ):
        load_blender(tmp_path).split("test")


def test_frame_without_transform_matrix(tmp_path):
    _write_nerf_folder(tmp_path)
    _edit_frames(tmp_path, "train", lambda fr: fr[1].pop("transform_matrix"))
    with pytest.raises(
        DatasetError, match="transforms_train.json frame 1: missing key 'transform_matrix'"
    ):
        load_blender(tmp_path).split("train")


def test_non_4x4_matrix(tmp_path):
    _write_nerf_folder(tmp_path)
    _edit_frames(tmp_path, "train", lambda fr: fr[0].update(transform_matrix=[[1, 0, 0]] * 3))
    with pytest.raises(DatasetError, match=r"frame 0: 'transform_matrix' must be a finite 4x4"):
        read_split(tmp_path, "train")


def test_wrong_size_image(tmp_path):
    _write_nerf_folder(tmp_path, n=3)
    Image.fromarray(_rgba(1, 6, 7)[0], "RGBA").save(tmp_path / "train" / "r_2.png")
    with pytest.raises(
        DatasetError,
        match=r"frame 2: image .*r_2\.png is 7x6 .* frame 0 of this "
        r"split is 8x6",
    ):
        load_blender(tmp_path).split("train")


@pytest.mark.parametrize(
    "bad",
    ["../outside/r_0", "./train/../../outside/r_0", "/etc/passwd", "..\\x\\r_0", "C:\\data\\r_0"],
)
def test_path_escaping_the_folder_is_refused(tmp_path, bad):
    root = tmp_path / "ds"
    _write_nerf_folder(root)
    (tmp_path / "outside").mkdir()
    Image.fromarray(_rgba(1)[0], "RGBA").save(tmp_path / "outside" / "r_0.png")
    _edit_frames(root, "train", lambda fr: fr[0].update(file_path=bad))
    with pytest.raises(DatasetError, match=r"frame 0: 'file_path' .* (absolute|contains '\.\.')"):
        load_blender(root).split("train")


def test_symlink_escaping_the_folder_is_refused(tmp_path):
    root = tmp_path / "ds"
    _write_nerf_folder(root)
    (tmp_path / "outside").mkdir()
    Image.fromarray(_rgba(1)[0], "RGBA").save(tmp_path / "outside" / "r_0.png")
    os.remove(root / "train" / "r_0.png")
    os.symlink(tmp_path / "outside" / "r_0.png", root / "train" / "r_0.png")
    with pytest.raises(DatasetError, match="outside the dataset folder"):
        load_blender(root).split("train")


def test_malformed_transforms_files(tmp_path):
    with pytest.raises(DatasetError, match="dataset folder not found"):
        load_blender(tmp_path / "nope")
    with pytest.raises(DatasetError, match="not a Blender-format dataset"):
        load_blender(tmp_path)
    (tmp_path / "transforms_train.json").write_text("{not json")
    with pytest.raises(DatasetError, match="transforms_train.json: not valid JSON"):
        load_blender(tmp_path).split("train")
    (tmp_path / "transforms_train.json").write_text(json.dumps({"frames": []}))
    with pytest.raises(DatasetError, match="missing top-level key 'camera_angle_x'"):
        load_blender(tmp_path).split("train")
    (tmp_path / "transforms_train.json").write_text(json.dumps({"camera_angle_x": 0.7}))
    with pytest.raises(DatasetError, match="'frames' must be a non-empty list"):
        load_blender(tmp_path).split("train")


def test_verify_detects_corruption(tmp_path):
    files = write_split(tmp_path, "train", _rgba(2), _poses(2), ANGLE)
    write_metadata(tmp_path, {}, files)
    assert verify_dataset(tmp_path)[0]
    with open(tmp_path / "train" / "r_1.png", "ab") as f:
        f.write(b"x")
    ok, reason = verify_dataset(tmp_path)
    assert not ok and "r_1.png checksum mismatch" in reason
    os.remove(tmp_path / "train" / "r_0.png")
    ok, reason = verify_dataset(tmp_path)
    assert not ok and "r_0.png missing" in reason


def test_written_dataset_is_standard_nerf_json(tmp_path):
    write_split(tmp_path, "val", _rgba(1), _poses(1), ANGLE)
    doc = json.loads((tmp_path / "transforms_val.json").read_text())
    assert set(doc) == {"camera_angle_x", "frames"}
    assert doc["frames"][0]["file_path"] == "./val/r_0"
    assert np.asarray(doc["frames"][0]["transform_matrix"]).shape == (4, 4)
    assert math.isclose(doc["camera_angle_x"], ANGLE)
    with Image.open(tmp_path / "val" / "r_0.png") as im:
        assert im.mode == "RGBA"
