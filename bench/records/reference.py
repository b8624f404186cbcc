"""Reference records: a report's records compacted to travel with it, written and read.

A committed report travels with the records it was made from, compacted
(``reports/NAME.records.json.gz`` beside ``reports/NAME.md``, :func:`reference_path`): every
record's config, hash, metrics with per-view values, curve, timings and provenance, less what
only the machine that ran it needs (renders and their hashes, tracebacks, the cost model's raw
timing samples). The file is deterministic: keys sorted, records in (scene, cell) order, gzip
with no name and mtime 0, so the same records give the same bytes. :func:`load_side` reads
either such a file or a results folder, for :mod:`nvsbench.bench.records.reproduce`'s check.
"""

from __future__ import annotations

import gzip
import json
import os
import tempfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from nvsbench.bench.records.results import InvalidRecord, check_record, find_records

REFERENCE_FORMAT = "nvsbench-reference-v1"
REFERENCE_SUFFIX = ".records.json.gz"
# Left out of a compact record: what only the machine that ran the cell needs.
DROP_KEYS = ("renders", "traceback", "_dir")
DROP_COST_KEYS = ("samples", "calibration")


class Unusable(ValueError):
    """Input that cannot be compared: a missing path, a file that is not records, no records."""


def reference_path(report: Path) -> Path:
    """Where a report's reference records live: ``NAME.records.json.gz`` beside ``NAME.md``."""
    report = Path(report)
    return report.with_name(report.stem + REFERENCE_SUFFIX)


def compact(rec: dict) -> dict:
    """A record without renders, traceback, raw cost samples and per-file dataset digests (the
    reference keeps those once per dataset)."""
    out = {k: v for k, v in rec.items() if k not in DROP_KEYS}
    if isinstance(out.get("cost"), dict):
        out["cost"] = {k: v for k, v in out["cost"].items() if k not in DROP_COST_KEYS}
    if isinstance(out.get("dataset"), dict):
        out["dataset"] = {k: v for k, v in out["dataset"].items() if k != "files"}
    return out


def dataset_files(records: list[dict]) -> dict[str, dict]:
    """Each dataset's per-file digests (sorted by file), keyed by its files digest."""
    out: dict[str, dict] = {}
    for r in records:
        ds = r.get("dataset") or {}
        if ds.get("files_sha256") and ds.get("files"):
            out[ds["files_sha256"]] = dict(sorted(ds["files"].items()))
    return out


def reference_doc(
    records: list[dict], report: str | None = None, commands: list[dict] | None = None
) -> dict:
    """The reference document of ``records``: compact records in (scene, cell) order, each
    dataset's per-file digests once, keyed by its files digest, and (when known) the commands
    that made them (:mod:`nvsbench.bench.records.command`)."""
    datasets = dataset_files(records)
    recs = sorted(
        (compact(r) for r in records), key=lambda r: (str(r.get("scene")), str(r["cell"]))
    )
    doc = {"format": REFERENCE_FORMAT, "report": report, "records": recs, "datasets": datasets}
    if commands:
        doc["commands"] = list(commands)
    return doc


def reference_bytes(doc: dict, compress: bool = True) -> bytes:
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str).encode()
    return gzip.compress(blob, compresslevel=9, mtime=0) if compress else blob


def write_reference(
    records: list[dict], out: Path, report: str | None = None, commands: list[dict] | None = None
) -> Path:
    """Write the reference records of ``records`` to ``out`` (gzip unless it ends in .json),
    atomically; return ``out``."""
    out = Path(out)
    data = reference_bytes(reference_doc(records, report, commands), compress=out.suffix != ".json")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return out


@dataclass
class Side:
    """One side of a comparison: its valid records, datasets' per-file digests, and problems."""

    label: str
    records: list[dict]
    datasets: dict[str, dict] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    commands: list[dict] = field(default_factory=list)  # what made the records, when known


def load_side(path: Path) -> Side:
    """A reference file (``.json.gz`` / ``.json``) or a results folder; :class:`Unusable` when
    it is neither or holds no record."""
    path = Path(path)
    if path.is_dir():
        records, problems = find_records(path)
        from nvsbench.bench.records.command import read_commands

        side = Side(str(path), records, dataset_files(records), problems, read_commands(path))
    elif path.is_file():
        side = _read_reference(path)
    else:
        raise Unusable(f"{path}: no such file or folder (a reference .records.json.gz or results)")
    if not side.records:
        raise Unusable(f"{path}: no valid result record in it" + _first_problem(side.problems))
    return side


def _first_problem(problems: list[str]) -> str:
    return f" ({len(problems)} invalid, e.g. {problems[0]})" if problems else ""


def _read_reference(path: Path) -> Side:
    try:
        raw = path.read_bytes()
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        doc = json.loads(raw)
    except (OSError, EOFError, ValueError, zlib.error) as e:  # JSON / UTF-8: ValueErrors
        raise Unusable(f"{path}: not a reference records file ({type(e).__name__}: {e})") from e
    if not isinstance(doc, dict) or doc.get("format") != REFERENCE_FORMAT:
        raise Unusable(f"{path}: not a reference records file (format is not {REFERENCE_FORMAT})")
    records, problems = [], []
    for i, rec in enumerate(doc.get("records") or []):
        try:
            check_record(rec, f"{path} record {i}")
        except InvalidRecord as e:
            problems.append(str(e))
            continue
        records.append(rec)
    from nvsbench.bench.records.command import valid_commands

    commands = valid_commands(doc.get("commands"))
    return Side(str(path), records, dict(doc.get("datasets") or {}), problems, commands)
