"""The result records the report and reproduction tests build: one record's common fields, and
where a results folder keeps it."""

from __future__ import annotations

from pathlib import Path

from nvsbench.bench.records.results import SCHEMA_VERSION, config_hash, write_json_atomic

PROTOCOL = {"name": "nvsbench-white-uint8-v1"}


def record(field: str, integrator: str, config: dict, cell: str, *, seed: int = 0, **fields):
    """A record of the scene ``toy`` at the smoke budget, hashed from ``config``: ``status``
    ok, one training second, cpu, commit 0…0 unless ``fields`` says otherwise; ``fields``
    (metrics, curve, cost, ...) are added or replace the defaults."""
    rec = {
        "schema_version": SCHEMA_VERSION,
        "cell": cell,
        "scene": "toy",
        "field": field,
        "integrator": integrator,
        "budget": "smoke",
        "seed": seed,
        "config": config,
        "config_hash": config_hash(config),
        "status": "ok",
        "timing": {"train_s": 1.0, "render_s_per_image": 0.01},
        "git": {"commit": "0" * 40, "dirty": False},
        "machine": {"device": "cpu"},
        "versions": {"torch": "x"},
    }
    return rec | fields


def write_record(root: Path, rec: dict) -> Path:
    """``rec`` as ``root/<scene>/<cell>/result.json``; its path."""
    path = Path(root) / rec["scene"] / rec["cell"] / "result.json"
    write_json_atomic(path, rec)
    return path
