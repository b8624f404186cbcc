"""Result records: one ``result.json`` per cell, written once, atomically, with provenance.

A record is only ever read through :func:`read_record`, which validates it: a truncated or
corrupt file, or one without the required keys, is reported as invalid (never read as a
result), and the runner reruns that cell. A record is never overwritten silently: a forced rerun
moves the old one to ``history/`` first.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import NotRequired, TypedDict

RECORD_NAME = "result.json"
# Bumped when the record layout changes; reports refuse records of another major version.
SCHEMA_VERSION = 1
STATUS_OK, STATUS_FAILED = "ok", "failed"
PACKAGES = (
    "torch",
    "numpy",
    "scipy",
    "trimesh",
    "pyrender",
    "scikit-image",
    "hydra-core",
    "pandas",
    "matplotlib",
    "Pillow",
)


# The record's schema. TypedDicts, so a record stays the plain JSON object it is on disk (reports
# and scripts index it like any dict) while its keys and types are declared in one place.
class GitInfo(TypedDict):
    commit: str | None  # HEAD, 40 hex digits
    dirty: bool | None  # uncommitted changes to the code (CODE_PATHS)


class DatasetInfo(TypedDict):
    root: str  # the dataset folder's name (its config hash for generated scenes)
    n_train: int
    n_test: int  # test views evaluated (the budget's test_views)
    resolution: list[int]  # [H, W]
    aabb: list[list[float]]  # [2, 3]
    checksum: str | None  # the generating config's hash
    files_sha256: str | None  # sha256 over the per-file hashes (see files_digest)
    files: NotRequired[dict[str, str] | None]  # relative path -> first 16 hex of its sha256
    # the machine that generated the files (nvs_meta.json's generated_on: OpenGL renderer, NumPy
    # SIMD level, CPU vector extensions); None for datasets written before it was recorded
    generated_on: NotRequired[dict | None]


class Calibration(TypedDict, total=False):
    record: str  # the reference cell's folder name
    steps: int
    train_s: float
    ref_units: float  # the reference cell's cost (bench.stats.cost); absent: scaled from train_s
    target_units: float  # the cost this cell was sized to spend
    idle_reference_s: float  # seconds per reference unit that turned budget.wall_s into units


class TrainInfo(TypedDict, total=False):
    steps: int  # planned
    steps_done: int
    batch_rays: int
    rays_per_s: float
    final_train_psnr: float
    stopped_by_time: bool
    loss_curve: list[float]  # about 100 photometric MSE values, evenly subsampled
    density_evals_per_ray: float
    color_evals_per_ray: float
    calibrated_from: Calibration  # only for a wall-time budget
    # FLOPs of one training step at the end of training (torch flop counter; None: not countable)
    flops_per_step: int | None
    n_params_end: int  # parameters after training (grown or pruned fields differ from n_params)


class CurvePoint(TypedDict):
    step: int  # optimiser steps done
    train_s: float  # training seconds so far (checkpoint evaluation excluded); increasing
    psnr: float  # on the curve's fixed held-out pixels (CurveSet)
    # Absent in older records:
    cpu_s: NotRequired[float]  # process CPU seconds of training so far (all threads)
    load: NotRequired[float | None]  # 1-minute load average at the checkpoint
    ref_units: NotRequired[float]  # cost so far in reference units (bench.stats.cost)
    idle_s: NotRequired[float]  # ref_units × the cell's idle reference seconds


class Cost(TypedDict, total=False):
    """The cost model's inputs and results (bench.stats.cost); absent in older records."""

    reference: str  # the reference workload's name (bench.stats.cost.REFERENCE_NAME)
    threads: int  # torch threads the reference (and training) ran at
    clock: (
        str  # the unit clock: "cpu" (one thread, or sleeping workers) or "wall" (cost.unit_clock)
    )
    omp_wait_policy: (
        str  # how idle OpenMP workers waited (bench.cell.threads): PASSIVE, ACTIVE, default
    )
    interval_s: float  # training seconds between interleaved samples
    # [train_s, wall_s, cpu_s, train_cpu_s] per interleaved reference sample (3 in older records)
    samples: list[list[float]]
    calibration: list[list[float]]  # [wall_s, cpu_s] per sample before training
    idle_reference_s: float  # the idle machine's reference seconds: median CPU s per thread
    median_reference_s: float  # on the unit clock
    ref_units: float  # the whole training run's cost in reference units
    idle_s: float  # ref_units × idle_reference_s


class CurveSet(TypedDict):
    split: str  # "val", or "test" when the dataset has no val split
    views: int  # the split's first `views` views
    pixels: int  # fixed pixels drawn from them (bench.cell.evaluate.curve_pixels)


class Timing(TypedDict, total=False):
    dataset_s: float
    train_s: float  # wall seconds; excludes curve_eval_s and probe_s
    cpu_s: float  # process CPU seconds of training (all threads; same exclusions)
    cpu_per_wall: float  # cpu_s / train_s: ≈ threads when nothing else ran, less under load
    probe_s: float  # the interleaved reference samples (bench.stats.cost), not in train_s
    load_start: float | None  # 1-minute load average when training started / ended
    load_end: float | None
    curve_eval_s: float  # the anytime curve's checkpoint evaluations
    compile_s: float  # torch.compile (compile=true) and compiled integrator kernels, not train_s
    eval_s: float
    geometry_s: float  # of eval_s: the geometry figures (bench/stats/geometry.py)
    render_s_per_image: float
    total_s: float


class Metrics(TypedDict, total=False):
    psnr: float
    ssim: float
    lpips: float | None  # None where its weights are not on disk (bench/stats/lpips.py)
    lpips_reason: str  # why lpips is None
    lpips_net: str  # the backbone (alex | vgg) when lpips is a number
    lpips_weights: dict[str, str]  # sha256 of its backbone and linear-head weight files
    per_view: list[dict[str, float]]  # one {metric: value} per test view, in view order
    # geometry (bench/stats/geometry.py): depth_error, depth_within, opacity_error, floaters,
    # surface_accuracy, surface_completeness (None where not computable), and why not
    geometry_reason: str
    surface_reason: str


class EvalCounts(TypedDict):
    density_evals_per_ray: float
    color_evals_per_ray: float


class Memory(TypedDict):
    peak_rss_mb: float
    cuda_peak_mb: float | None


class _RecordHeader(TypedDict):
    """Keys every record has, whatever its status."""

    schema_version: int
    status: str  # STATUS_OK | STATUS_FAILED
    cell: str  # folder name: field-integrator-budget-s<seed>-<hash prefix>
    config: dict  # the identity config (resolved; see bench.cell.run.identity_config)
    config_hash: str
    seed: int


class Record(_RecordHeader, total=False):
    """One cell's ``result.json``. Keys beyond the header depend on how far the cell got."""

    scene: str
    field: str
    integrator: str
    budget: str
    git: GitInfo
    versions: dict[str, str | None]
    machine: dict
    started_at: str
    finished_at: str
    dataset: DatasetInfo
    n_params: int
    train: TrainInfo
    curve: list[CurvePoint]  # the anytime curve (absent with curve.points=0 and in older records)
    curve_set: CurveSet
    timing: Timing
    metrics: Metrics
    eval_counts: EvalCounts
    renders: dict[str, str]  # file name -> sha256
    protocol: dict
    memory: Memory
    cost: Cost
    # a failed cell
    error: str  # "ExceptionType: message"
    failed_phase: str  # the runner step that raised
    traceback: str
    failed_step: int  # TrainingDiverged only
    failed_loss: float


REQUIRED_KEYS = tuple(sorted(_RecordHeader.__required_keys__))
# An ok record also carries its results.
REQUIRED_OK_KEYS = ("metrics", "timing")


class InvalidRecord(ValueError):
    """A ``result.json`` that cannot be trusted as a result (truncated, corrupt, incomplete)."""


def config_hash(config: dict) -> str:
    """sha256 of the canonical JSON of a resolved config (keys sorted)."""
    blob = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def write_json_atomic(path: Path, obj: Record | dict) -> None:
    """Write JSON to a temporary file in the same folder, fsync, then rename over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=2, sort_keys=True, default=str)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_record(path: Path) -> Record:
    """Load and validate a record; raises :class:`InvalidRecord` with the reason."""
    path = Path(path)
    try:
        with open(path) as f:
            rec = json.load(f)
    except FileNotFoundError:
        raise
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InvalidRecord(f"{path}: not valid JSON ({e})") from e
    check_record(rec, str(path))
    return rec


def check_record(rec, where: str) -> None:
    """Raise :class:`InvalidRecord` (naming ``where``) unless ``rec`` is a record to trust."""
    if not isinstance(rec, dict):
        raise InvalidRecord(f"{where}: top level is not an object")
    missing = [k for k in REQUIRED_KEYS if k not in rec]
    if rec.get("status") == STATUS_OK:
        missing += [k for k in REQUIRED_OK_KEYS if k not in rec]
    if missing:
        raise InvalidRecord(f"{where}: missing keys {missing}")
    if rec["schema_version"] != SCHEMA_VERSION:
        raise InvalidRecord(f"{where}: schema_version {rec['schema_version']} != {SCHEMA_VERSION}")
    if rec["status"] not in (STATUS_OK, STATUS_FAILED):
        raise InvalidRecord(f"{where}: unknown status {rec['status']!r}")
    if config_hash(rec["config"]) != rec["config_hash"]:
        raise InvalidRecord(f"{where}: config_hash does not match its config")


def archive_record(path: Path) -> Path | None:
    """Move an existing record to ``history/result-<time>.json`` beside it (never delete)."""
    path = Path(path)
    if not path.exists():
        return None
    hist = path.parent / "history"
    hist.mkdir(exist_ok=True)
    dest = hist / f"result-{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}.json"
    os.replace(path, dest)
    return dest


def find_records(root: Path) -> tuple[list[Record], list[str]]:
    """All valid records under ``root`` (skipping ``history/``), and the invalid ones' reasons."""
    records, problems = [], []
    for p in sorted(Path(root).rglob(RECORD_NAME)):
        if "history" in p.parts:
            continue
        try:
            rec = read_record(p)
        except InvalidRecord as e:
            problems.append(str(e))
            continue
        rec["_dir"] = str(p.parent)
        records.append(rec)
    return records, problems


def files_digest(meta: dict | None) -> str | None:
    """sha256 over a generated dataset's per-file hashes (``meta["files"]``), or None
    (:func:`nvsbench.scenes.blender.files_digest`, which ``nvs-scene`` checks too)."""
    from nvsbench.scenes.blender import files_digest as digest

    return digest(meta)


FILE_DIGEST_CHARS = 16  # enough to tell two versions of a file apart


def short_file_digests(meta: dict | None) -> dict[str, str] | None:
    """A generated dataset's per-file sha256 (``meta["files"]``), shortened, or None."""
    files = (meta or {}).get("files")
    if not files:
        return None
    return {name: files[name][:FILE_DIGEST_CHARS] for name in sorted(files)}


# The folders whose contents make the numbers: uncommitted changes elsewhere (a report being
# regenerated under reports/, notes, tests) do not make a record's code "dirty".
CODE_PATHS = ("bench", "methods", "scenes", "configs", "pyproject.toml")


def git_info(repo_dir: Path | None = None) -> GitInfo:
    """Commit hash and whether the code (:data:`CODE_PATHS`) had uncommitted changes
    (``None`` outside git). Only a checkout whose top level is ``repo_dir`` counts: an installed
    wheel that happens to sit inside some other repository records no commit, not that one's."""
    cwd = (repo_dir or Path(__file__).resolve().parents[2]).resolve()
    try:
        top = subprocess.run(
            ["git", "rev-parse", "--show-toplevel"],
            cwd=cwd,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        if Path(top).resolve() != cwd:
            return {"commit": None, "dirty": None}
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS],
                cwd=cwd,
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()
        )
        return {"commit": commit, "dirty": dirty}
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}


def package_versions() -> dict:
    out = {"python": sys.version.split()[0]}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def machine_info(device: str, cpu_kernels: str | None = None) -> dict:
    import torch

    from nvsbench.bench.cell.threads import wait_policy
    from nvsbench.scenes.machine import cpu_vector_extensions, numpy_simd

    info = {
        "device": device,
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        # the vector width torch's CPU kernels dispatch to (e.g. AVX2, AVX512; the environment
        # variable ATEN_CPU_CAPABILITY lowers it): some kernels round differently at another
        # width, so numbers repeat only at the same capability
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        # the cpu_kernels setting that chose it (bench.cell.resources.pin_cpu_kernels), and the
        # environment variable as the process saw it
        "cpu_kernels": cpu_kernels,
        "aten_cpu_capability_env": os.environ.get("ATEN_CPU_CAPABILITY"),
        # how idle OpenMP workers wait (bench.cell.threads): PASSIVE sleeps, the default spins
        **wait_policy(),
        # what can make this machine's numbers (or a dataset it generates) differ in bits:
        # NumPy's SIMD dispatch level and the CPU's vector extensions (scenes/machine.py; the
        # OpenGL renderer that drew the dataset is in the dataset block's generated_on)
        "numpy_simd": numpy_simd(),
        "cpu_vector_extensions": cpu_vector_extensions(),
    }
    if device.startswith("cuda") and torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(0)
    return info
