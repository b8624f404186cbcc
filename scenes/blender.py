"""Read and write datasets in the NeRF Blender format (NeRF-synthetic layout).

Layout (docs/design.md §3)::

    root/
      transforms_train.json   {"camera_angle_x": fov_x, "frames": [{"file_path": "./train/r_0",
      transforms_val.json                                          "transform_matrix": 4x4}]}
      transforms_test.json
      train/r_0.png ...       RGBA PNG, straight (unassociated) alpha
      train/r_0_depth.npy     (ours, optional) float32 [H, W], distance along −Z, 0 = no hit
      nvs_meta.json           (ours, optional) scene name, config, aabb, files + sha256
      mesh.ply                (ours, optional) the scene's mesh in the same world frame

The reader accepts any NeRF-synthetic-style folder: any subset of the splits, ``file_path``
with or without ``./`` and with or without an image extension (``.png`` is appended when
there is none). Images may be RGBA or RGB (RGB is read as fully opaque, alpha = 1); other
8-bit modes (grey, palette) are converted to RGBA by Pillow. Every image of a split must have
the same size.

Datasets are untrusted input: JSON only, nothing executed; a ``file_path`` may not be absolute
or contain ``..``, and must resolve (symlinks included) inside the dataset folder.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath

import numpy as np
from PIL import Image

from nvsbench.scenes.cameras import focal_from_fov

SPLITS = ("train", "val", "test")
METADATA_FILE = "nvs_meta.json"
MESH_FILE = "mesh.ply"
DEPTH_SUFFIX = "_depth.npy"
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")
# The standard NeRF-synthetic scene box, used when a dataset's metadata states none.
DEFAULT_NERF_SYNTHETIC_AABB = np.array([[-1.5, -1.5, -1.5], [1.5, 1.5, 1.5]])
# Pillow modes read as 8-bit per channel (converted to RGBA); anything else is refused.
ACCEPTED_IMAGE_MODES = ("RGBA", "RGB", "LA", "L", "P")


class DatasetError(ValueError):
    """A malformed dataset: the message names the file, the frame and the key."""


@dataclass
class BlenderSplit:
    """One split, fully loaded.

    Attributes:
        images: ``[N, H, W, 4]`` float32, straight alpha in [0, 1].
        poses: ``[N, 4, 4]`` float32 camera-to-world (OpenGL convention).
        focal: focal length in pixels (after downscaling).
        height, width: image size in pixels (after downscaling).
        file_paths: the frames' ``file_path`` values as written in the JSON.
        depths: ``[N, H, W]`` float32 (0 = no hit) when every frame has a depth file, else None.
    """

    images: np.ndarray
    poses: np.ndarray
    focal: float
    height: int
    width: int
    file_paths: list[str]
    depths: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.images)

    @property
    def camera_angle_x(self) -> float:
        return 2.0 * math.atan(0.5 * self.width / self.focal)


class _LazySplits(Mapping):
    """``name -> BlenderSplit``; a split is read on first access and kept."""

    def __init__(self, dataset: BlenderDataset):
        self._ds = dataset

    def __getitem__(self, name: str) -> BlenderSplit:
        return self._ds.split(name)

    def __iter__(self) -> Iterator[str]:
        return iter(self._ds.available_splits)

    def __len__(self) -> int:
        return len(self._ds.available_splits)


@dataclass
class BlenderDataset:
    """A dataset folder: scene box, metadata, and its splits (loaded lazily)."""

    root: Path
    aabb: np.ndarray
    metadata: dict
    available_splits: tuple[str, ...]
    downscale: int = 1
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def splits(self) -> Mapping[str, BlenderSplit]:
        return _LazySplits(self)

    def split(self, name: str) -> BlenderSplit:
        if name not in self.available_splits:
            raise KeyError(
                f"dataset {self.root} has no split {name!r} (no transforms_{name}.json); "
                f"available splits: {list(self.available_splits)}"
            )
        if name not in self._cache:
            self._cache[name] = read_split(self.root, name, self.downscale)
        return self._cache[name]


# --- Image helpers ---


def downsample_premultiplied(rgba_premult: np.ndarray, factor: int) -> np.ndarray:
    """Box-average ``[H*f, W*f, 4]`` premultiplied RGBA to ``[H, W, 4]`` (still premultiplied)."""
    if factor == 1:
        return rgba_premult
    h, w = rgba_premult.shape[0] // factor, rgba_premult.shape[1] // factor
    return rgba_premult.reshape(h, factor, w, factor, -1).mean(axis=(1, 3))


def downsample_straight(rgba: np.ndarray, factor: int) -> np.ndarray:
    """Area-average straight-alpha RGBA ``[H*f, W*f, 4]``: average premultiplied, then divide."""
    if factor == 1:
        return rgba
    pre = np.concatenate([rgba[..., :3] * rgba[..., 3:4], rgba[..., 3:4]], axis=-1)
    pre = downsample_premultiplied(pre, factor)
    a = pre[..., 3:4]
    rgb = np.where(a > 0, pre[..., :3] / np.maximum(a, np.finfo(np.float32).tiny), 0.0)
    return np.concatenate([np.clip(rgb, 0.0, 1.0), a], axis=-1).astype(np.float32)


def downsample_depth(depth: np.ndarray, factor: int) -> np.ndarray:
    """``[H*f, W*f]`` depth (0 = no hit) → ``[H, W]``: harmonic mean of the hit sub-samples.

    The harmonic mean is exact at the pixel centre for a plane (1/z is affine in screen space
    and the sub-samples are symmetric about the centre); a pixel with no hit stays 0.
    """
    if factor == 1:
        return depth.astype(np.float32)
    h, w = depth.shape[0] // factor, depth.shape[1] // factor
    blocks = depth.reshape(h, factor, w, factor).astype(np.float64)
    hit = blocks > 0
    inv_sum = np.where(hit, 1.0 / np.where(hit, blocks, 1.0), 0.0).sum(axis=(1, 3))
    n_hit = hit.sum(axis=(1, 3))
    return np.where(n_hit > 0, n_hit / np.where(n_hit > 0, inv_sum, 1.0), 0.0).astype(np.float32)


def to_uint8(x: np.ndarray) -> np.ndarray:
    """Float [0, 1] → uint8 by clamping and rounding (exactly what a PNG stores)."""
    return np.round(np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0) * 255.0).astype(np.uint8)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# --- Writing ---


def write_split(
    root: Path,
    split: str,
    rgba: np.ndarray,
    poses: np.ndarray,
    camera_angle_x: float,
    depth: np.ndarray | None = None,
) -> list[str]:
    """Write one split: ``transforms_<split>.json``, ``<split>/r_<i>.png`` (+ ``_depth.npy``).

    Args:
        rgba: ``[N, H, W, 4]`` straight alpha, uint8 or float in [0, 1] (quantised by rounding).
        poses: ``[N, 4, 4]`` camera-to-world.
        depth: optional ``[N, H, W]`` float32.

    Returns:
        The written files, relative to ``root`` (POSIX separators).
    """
    root = Path(root)
    rgba = np.asarray(rgba)
    if rgba.ndim != 4 or rgba.shape[-1] != 4:
        raise ValueError(f"rgba must be [N, H, W, 4], got {rgba.shape}")
    if len(poses) != len(rgba) or (depth is not None and len(depth) != len(rgba)):
        raise ValueError("rgba, poses and depth must have the same number of views")
    img8 = rgba if rgba.dtype == np.uint8 else to_uint8(rgba)
    (root / split).mkdir(parents=True, exist_ok=True)
    frames, written = [], []
    for i in range(len(img8)):
        rel = f"{split}/r_{i}"
        Image.fromarray(np.ascontiguousarray(img8[i])).save(root / f"{rel}.png")  # RGBA
        written.append(f"{rel}.png")
        if depth is not None:
            np.save(root / f"{rel}{DEPTH_SUFFIX}", np.asarray(depth[i], dtype=np.float32))
            written.append(f"{rel}{DEPTH_SUFFIX}")
        frames.append(
            {
                "file_path": f"./{rel}",
                "transform_matrix": np.asarray(poses[i], dtype=np.float64).tolist(),
            }
        )
    doc = {"camera_angle_x": float(camera_angle_x), "frames": frames}
    name = f"transforms_{split}.json"
    (root / name).write_text(json.dumps(doc, indent=2))
    written.append(name)
    return written


def files_digest(meta: Mapping | None) -> str | None:
    """A generated dataset's digest: sha256 over its per-file hashes (``meta["files"]``, what
    ``nvs_meta.json`` lists; the metadata file itself is not among them), or None."""
    files = (meta or {}).get("files")
    if not files:
        return None
    text = json.dumps(sorted(files.items()), separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def write_metadata(root: Path, metadata: dict, files: list[str]) -> None:
    """Write ``nvs_meta.json``: ``metadata`` plus ``files`` (relative path -> sha256)."""
    root = Path(root)
    doc = dict(metadata)
    doc["files"] = {f: sha256_file(root / f) for f in sorted(files)}
    (root / METADATA_FILE).write_text(json.dumps(doc, indent=2, sort_keys=True))


def verify_dataset(root: Path) -> tuple[bool, str]:
    """Check a generated dataset against its metadata: every listed file exists, same sha256.

    Returns ``(ok, reason)``; ``reason`` says what is wrong when not ok.
    """
    root = Path(root)
    meta_path = root / METADATA_FILE
    if not meta_path.is_file():
        return False, f"{meta_path} missing"
    try:
        files = json.loads(meta_path.read_text())["files"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        return False, f"{meta_path} unreadable: {e}"
    if not files:
        return False, f"{meta_path} lists no files"
    for rel, digest in files.items():
        p = root / rel
        if not p.is_file():
            return False, f"{p} missing"
        if sha256_file(p) != digest:
            return False, f"{p} checksum mismatch"
    return True, "ok"


# --- Reading ---


def _safe_image_path(root: Path, file_path, where: str) -> Path:
    """Resolve a frame's ``file_path`` inside ``root``; refuse anything that escapes it."""
    if not isinstance(file_path, str) or not file_path:
        raise DatasetError(f"{where}: 'file_path' must be a non-empty string, got {file_path!r}")
    if (
        PurePosixPath(file_path).is_absolute()
        or PureWindowsPath(file_path).is_absolute()
        or PureWindowsPath(file_path).drive
        or file_path.startswith(("/", "\\"))
    ):
        raise DatasetError(
            f"{where}: 'file_path' {file_path!r} is absolute; paths must be relative to the "
            f"dataset folder {root}"
        )
    parts = PureWindowsPath(file_path).parts  # splits on both / and \
    if ".." in parts:
        raise DatasetError(
            f"{where}: 'file_path' {file_path!r} contains '..' and could escape the dataset "
            f"folder {root}"
        )
    rel = Path(*[p for p in parts if p not in (".", "")])
    if rel.suffix.lower() not in IMAGE_EXTENSIONS:
        rel = rel.with_name(rel.name + ".png")
    path = root / rel
    resolved, root_resolved = path.resolve(), root.resolve()
    if not resolved.is_relative_to(root_resolved):
        raise DatasetError(
            f"{where}: 'file_path' {file_path!r} resolves to {resolved}, outside the dataset "
            f"folder {root_resolved}"
        )
    return path


def _read_image(path: Path, where: str) -> np.ndarray:
    """``[H, W, 4]`` float32 straight alpha; RGB is read with alpha = 1."""
    if not path.is_file():
        raise DatasetError(f"{where}: image file not found: {path}")
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode not in ACCEPTED_IMAGE_MODES:
                raise DatasetError(
                    f"{where}: image {path} has mode {im.mode!r}; expected 8-bit RGBA or RGB "
                    f"(one of {ACCEPTED_IMAGE_MODES})"
                )
            arr = np.asarray(im.convert("RGBA"), dtype=np.float32) / 255.0
    except DatasetError:
        raise
    except Exception as e:  # Pillow raises several types for a corrupt file
        raise DatasetError(f"{where}: cannot read image {path}: {e}") from e
    return arr


def _load_json(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: not valid JSON: {e}") from e
    if not isinstance(doc, dict):
        raise DatasetError(f"{path}: top level must be a JSON object, got {type(doc).__name__}")
    return doc


def read_split(root: Path, split: str, downscale: int = 1) -> BlenderSplit:
    """Read ``transforms_<split>.json`` and its images (see the module docstring)."""
    root = Path(root)
    if not isinstance(downscale, int) or downscale < 1:
        raise ValueError(f"downscale must be a positive integer, got {downscale!r}")
    tpath = root / f"transforms_{split}.json"
    if not tpath.is_file():
        raise DatasetError(f"transforms file not found: {tpath}")
    doc = _load_json(tpath)
    if "camera_angle_x" not in doc:
        raise DatasetError(f"{tpath}: missing top-level key 'camera_angle_x'")
    try:
        angle = float(doc["camera_angle_x"])
    except (TypeError, ValueError) as e:
        raise DatasetError(
            f"{tpath}: 'camera_angle_x' must be a number, got {doc['camera_angle_x']!r}"
        ) from e
    frames = doc.get("frames")
    if not isinstance(frames, list) or not frames:
        raise DatasetError(f"{tpath}: key 'frames' must be a non-empty list")
    images, poses, file_paths, depths = [], [], [], []
    size = None
    for i, fr in enumerate(frames):
        where = f"{tpath} frame {i}"
        if not isinstance(fr, dict):
            raise DatasetError(f"{where}: a frame must be a JSON object")
        if "file_path" not in fr:
            raise DatasetError(f"{where}: missing key 'file_path'")
        if "transform_matrix" not in fr:
            raise DatasetError(f"{where}: missing key 'transform_matrix'")
        try:
            pose = np.asarray(fr["transform_matrix"], dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise DatasetError(f"{where}: 'transform_matrix' is not a numeric matrix") from e
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise DatasetError(
                f"{where}: 'transform_matrix' must be a finite 4x4 matrix, got shape {pose.shape}"
            )
        path = _safe_image_path(root, fr["file_path"], where)
        img = _read_image(path, where)
        if size is None:
            size = img.shape[:2]
        elif img.shape[:2] != size:
            raise DatasetError(
                f"{where}: image {path} is {img.shape[1]}x{img.shape[0]} (WxH) but frame 0 of "
                f"this split is {size[1]}x{size[0]}; all images of a split must have one size"
            )
        dpath = path.with_name(path.stem + DEPTH_SUFFIX)
        depths.append(np.load(dpath, allow_pickle=False) if dpath.is_file() else None)
        images.append(img)
        poses.append(pose)
        file_paths.append(fr["file_path"])
    h, w = size
    if h % downscale or w % downscale:
        raise DatasetError(f"{tpath}: image size {w}x{h} is not divisible by downscale={downscale}")
    images = np.stack(images)
    if downscale > 1:
        images = np.stack([downsample_straight(im, downscale) for im in images])
    depth_arr = None
    if all(d is not None and d.shape == (h, w) for d in depths):
        depth_arr = np.stack([downsample_depth(d, downscale) for d in depths])
    return BlenderSplit(
        images=images.astype(np.float32),
        poses=np.stack(poses).astype(np.float32),
        focal=focal_from_fov(w, angle) / downscale,
        height=h // downscale,
        width=w // downscale,
        file_paths=file_paths,
        depths=depth_arr,
    )


def load_blender(root, downscale: int = 1) -> BlenderDataset:
    """Open a Blender-format dataset folder (splits are read on first use).

    ``aabb`` comes from ``nvs_meta.json`` when present, else
    :data:`DEFAULT_NERF_SYNTHETIC_AABB`; ``downscale`` area-averages images by that integer
    factor (premultiplied colour averaged, then divided) and divides the focal length.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"dataset folder not found: {root}")
    available = tuple(s for s in SPLITS if (root / f"transforms_{s}.json").is_file())
    if not available:
        raise DatasetError(
            f"{root} holds no transforms_{{{','.join(SPLITS)}}}.json: not a Blender-format dataset"
        )
    metadata: dict = {}
    aabb = DEFAULT_NERF_SYNTHETIC_AABB.copy()
    meta_path = root / METADATA_FILE
    if meta_path.is_file():
        metadata = _load_json(meta_path)
        if "aabb" in metadata:
            aabb = np.asarray(metadata["aabb"], dtype=np.float64)
            if aabb.shape != (2, 3) or not (aabb[1] > aabb[0]).all():
                raise DatasetError(f"{meta_path}: 'aabb' must be [[min x,y,z], [max x,y,z]]")
    if not isinstance(downscale, int) or downscale < 1:
        raise ValueError(f"downscale must be a positive integer, got {downscale!r}")
    return BlenderDataset(
        root=root, aabb=aabb, metadata=metadata, available_splits=available, downscale=downscale
    )
