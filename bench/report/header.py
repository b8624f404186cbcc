"""The head of a report: its title and question, the cells, the command that made the records
and the one that reruns them, the datasets' generation, the takeaways and the provenance (the
first section :func:`nvsbench.bench.report.writer.write_report` writes)."""

from __future__ import annotations

import pandas as pd

from nvsbench.bench.records.results import STATUS_OK
from nvsbench.bench.report.tables import takeaway


def thread_counts(records: list[dict]) -> list[str]:
    """The torch thread counts the records ran at, sorted."""
    return sorted({str((r.get("machine") or {}).get("torch_threads", "?")) for r in records})


def dataset_names(records: list[dict]) -> list[str]:
    """``SCENE DIGEST`` (12 hex digits of the files' sha256) of each dataset the records use."""
    return sorted(
        {
            f"{r.get('scene', '?')} {((r.get('dataset') or {}).get('files_sha256') or '?')[:12]}"
            for r in records
        }
    )


def provenance(records: list[dict]) -> str:
    commits = sorted({(r.get("git") or {}).get("commit") or "unknown" for r in records})
    dirty = sorted(
        {
            (r.get("git") or {}).get("commit") or "unknown"
            for r in records
            if (r.get("git") or {}).get("dirty")
        }
    )
    devices = sorted({(r.get("machine") or {}).get("device", "?") for r in records})
    procs = sorted({(r.get("machine") or {}).get("processor", "?") for r in records})
    threads = thread_counts(records)
    caps = sorted(
        {c for r in records if (c := (r.get("machine") or {}).get("cpu_capability")) is not None}
    )
    modes = sorted(
        {m for r in records if (m := (r.get("machine") or {}).get("cpu_kernels")) is not None}
    )
    waits = sorted(
        {w for r in records if (w := (r.get("machine") or {}).get("omp_wait_policy")) is not None}
    )
    protos = sorted(
        {(r.get("protocol") or {}).get("name", "?") for r in records if r["status"] == STATUS_OK}
    )
    datasets = dataset_names(records)
    v = records[0].get("versions", {}) if records else {}
    lines = [
        f"- protocol: {', '.join(protos)}",
        f"- code: commit {', '.join(c[:12] for c in commits)}"
        + (
            f"; records of {', '.join(c[:12] for c in dirty)} ran with uncommitted code changes"
            if dirty
            else " (committed code, no local changes)"
        ),
        f"- device: {', '.join(devices)}; processor: {', '.join(procs)}; torch threads: "
        f"{', '.join(threads)}"
        + (f"; torch CPU kernels: {', '.join(caps)}" if caps else "")
        + (f" (cpu_kernels={', '.join(modes)})" if modes else "")
        + (f"; OpenMP wait policy: {', '.join(waits)}" if waits else ""),
        "- versions: " + ", ".join(f"{k} {val}" for k, val in v.items() if val),
        "- datasets (scene, sha256 of its files): " + ", ".join(datasets),
    ]
    return "\n".join(lines)


def reproduce_lines(name: str, commands: list[dict], records: list[dict]) -> list[str]:
    """The command(s) that made the records, their thread count, the one that reruns and
    checks them, and the datasets they rest on (:mod:`nvsbench.bench.records.command`)."""
    if not commands:
        return []
    threads = thread_counts(records)
    parts = " ".join(f"`{c['command']}`" for c in commands)
    sample = sample_overrides(records)
    lines = [
        ("Command" if len(commands) == 1 else f"Commands (its {len(commands)} parts)")
        + f": {parts} ({', '.join(threads)} torch thread(s)"
        + (", pinned by the experiment's config" if all(c.get("threads") for c in commands) else "")
        + f"). Rerun into a fresh folder and checked against `{name}.records.json.gz`: "
        f"`nvs-report reproduce {name}`"
        + (
            f" (a sample, its fastest cell: `nvs-report reproduce {name} {sample}`)."
            if sample
            else "."
        )
    ]
    return [*lines, ""]


def sample_overrides(records: list[dict]) -> str:
    """The overrides that narrow a rerun to the fastest cell of ``records`` (its field,
    integrator, seed, and n_color where it was swept); empty without records."""
    ok = [r for r in records if r.get("status") == STATUS_OK] or records
    if not ok:
        return ""
    r = min(ok, key=lambda r: float((r.get("timing") or {}).get("train_s") or 0.0))

    def n_color(x):
        return ((x.get("config") or {}).get("integrator") or {}).get("n_color")

    same = [
        x
        for x in records
        if (x.get("field"), x.get("integrator")) == (r.get("field"), r.get("integrator"))
    ]
    parts = [f"field={r.get('field')}", f"integrator={r.get('integrator')}"]
    if len({x.get("seed") for x in same}) > 1:
        parts.append(f"seed={r.get('seed')}")
    if len({n_color(x) for x in same}) > 1:  # the colour budget was swept
        parts.append(f"integrator.n_color={r['config']['integrator']['n_color']}")
    return " ".join(parts)


def dataset_lines(records: list[dict]) -> list[str]:
    """Each scene's dataset digest and whether it is the generation its scene config names."""
    from nvsbench.bench.config.catalog import expected_digest

    items = []
    seen = {
        (str(r.get("scene")), ds.get("files_sha256") or "?", ds.get("checksum"))
        for r in records
        if isinstance(ds := r.get("dataset") or {}, dict)
    }
    for scene, digest, key in sorted(seen, key=str):
        want = expected_digest(scene, key)
        note = (
            "the generation configs/scene names"
            if want and digest.startswith(want)
            else f"not the {want[:12]} configs/scene names"
            if want
            else "configs/scene names no digest for it"
        )
        items.append(f"`{scene}` {digest[:12]} ({note})")
    return [f"Dataset generation: {'; '.join(items)}.", ""] if items else []


def header_lines(
    df: pd.DataFrame,
    records: list[dict],
    name: str,
    commands: list[dict] | None = None,
    question: str | None = None,
) -> list[str]:
    """Title, the question, cell counts, the command and datasets, the takeaways and the
    provenance (or that no record was found)."""
    lines = [f"# Benchmark report: {name}", ""]
    if question:
        lines += [f"**Question.** {question}", ""]
    if df.empty:
        return lines + ["No result records found.", ""]
    n_ok = int((df.status == STATUS_OK).sum())
    return lines + [
        f"{len(df)} cells ({n_ok} ok, {len(df) - n_ok} failed) from result records.",
        "",
        *reproduce_lines(name, commands or [], records),
        *dataset_lines(records),
        *_takeaway_lines(df),
        "## Provenance",
        "",
        provenance(records),
        "",
    ]


def _takeaway_lines(df: pd.DataFrame) -> list[str]:
    """Per scene, from the records: the best cell, its verdict against the runner-up, the
    fastest (:func:`~nvsbench.bench.report.tables.takeaway`)."""
    items = []
    for scene, g in df.groupby("scene"):
        t = takeaway(g[g.status == STATUS_OK])
        if t:
            items.append(f"- `{scene}`: {t}")
    return ["## Takeaways", "", *items, ""] if items else []
