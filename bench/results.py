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

RECORD_NAME = "result.json"
# Bumped when the record layout changes; reports refuse records of another major version.
SCHEMA_VERSION = 1
REQUIRED_KEYS = ("schema_version", "status", "cell", "config", "config_hash", "seed")
REQUIRED_OK_KEYS = ("metrics", "timing")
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


class InvalidRecord(ValueError):
    """A ``result.json`` that cannot be trusted as a result (truncated, corrupt, incomplete)."""


def config_hash(config: dict) -> str:
    """sha256 of the canonical JSON of a resolved config (keys sorted)."""
    blob = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def write_json_atomic(path: Path, obj: dict) -> None:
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


def read_record(path: Path) -> dict:
    """Load and validate a record; raises :class:`InvalidRecord` with the reason."""
    path = Path(path)
    try:
        with open(path) as f:
            rec = json.load(f)
    except FileNotFoundError:
        raise
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InvalidRecord(f"{path}: not valid JSON ({e})") from e
    if not isinstance(rec, dict):
        raise InvalidRecord(f"{path}: top level is not an object")
    missing = [k for k in REQUIRED_KEYS if k not in rec]
    if rec.get("status") == STATUS_OK:
        missing += [k for k in REQUIRED_OK_KEYS if k not in rec]
    if missing:
        raise InvalidRecord(f"{path}: missing keys {missing}")
    if rec["schema_version"] != SCHEMA_VERSION:
        raise InvalidRecord(f"{path}: schema_version {rec['schema_version']} != {SCHEMA_VERSION}")
    if rec["status"] not in (STATUS_OK, STATUS_FAILED):
        raise InvalidRecord(f"{path}: unknown status {rec['status']!r}")
    if config_hash(rec["config"]) != rec["config_hash"]:
        raise InvalidRecord(f"{path}: config_hash does not match its config")
    return rec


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


def find_records(root: Path) -> tuple[list[dict], list[str]]:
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
    """sha256 over a generated dataset's per-file hashes (``meta["files"]``), or None."""
    files = (meta or {}).get("files")
    if not files:
        return None
    text = json.dumps(sorted(files.items()), separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def git_info(repo_dir: Path | None = None) -> dict:
    """Commit hash and whether the work tree had uncommitted changes (``None`` outside git)."""
    cwd = repo_dir or Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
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


def machine_info(device: str) -> dict:
    import torch

    info = {
        "device": device,
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
    }
    if device.startswith("cuda") and torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(0)
    return info
