"""The command that made a results folder, kept beside its records so that its report can name
it and ``nvs-report reproduce`` can run it again.

At the end of a multirun the report callback appends the sweep's command line (``nvs-bench -m``
and its overrides, less the ones that only say where files go) to ``COMMAND_NAME`` in the
results folder; a folder filled in parts (an experiment's cells are independent) lists each
part's command once. The reference records carry the list (``nvs-report export``).
"""

from __future__ import annotations

import json
import os
import shlex
import tempfile
from pathlib import Path

COMMAND_NAME = "nvs_command.json"
# Overrides that say where files go, not what is computed: left out of the command a report
# names, and set afresh by ``nvs-report reproduce``.
PLACE_KEYS = ("results_dir", "cache_dir", "hydra.callbacks.report.out_dir")
PLACE_PREFIXES = ("hydra.callbacks.report.overwrite", "hydra.sweep.", "hydra.run.")


def _key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def computing(overrides: list[str]) -> list[str]:
    """``overrides`` less the ones that only place files (:data:`PLACE_KEYS`)."""
    return [
        o for o in overrides if _key(o) not in PLACE_KEYS and not _key(o).startswith(PLACE_PREFIXES)
    ]


def command_line(overrides: list[str]) -> str:
    """The shell line ``nvs-bench -m OVERRIDES`` (quoted where the shell needs it)."""
    return " ".join(["nvs-bench", "-m", *(shlex.quote(o) for o in overrides)])


def sweep_entry(cfg) -> dict:
    """The command of the multirun whose Hydra config is ``cfg``: its experiment, its
    overrides (computing ones only), the shell line and the torch threads it pinned."""
    hydra = cfg.hydra
    overrides = computing([str(o) for o in hydra.overrides.task])
    choices = hydra.runtime.choices if "runtime" in hydra else {}
    threads = cfg.get("threads") if hasattr(cfg, "get") else None
    return {
        "experiment": choices.get("experiment") if choices else None,
        "overrides": overrides,
        "command": command_line(overrides),
        "threads": threads,
    }


def read_commands(results_dir: Path) -> list[dict]:
    """The commands recorded in ``results_dir`` (an unreadable file reads as none)."""
    p = Path(results_dir) / COMMAND_NAME
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return []
    return valid_commands(data.get("commands"))


def valid_commands(items) -> list[dict]:
    """The entries of a commands list (a results folder's or a reference file's) that name a
    command; anything else in it is ignored."""
    return [c for c in items or [] if isinstance(c, dict) and c.get("command")]


def record_command(results_dir: Path, entry: dict) -> Path:
    """Add ``entry`` to ``results_dir``'s commands (once; written atomically)."""
    results_dir = Path(results_dir)
    commands = [c for c in read_commands(results_dir) if c.get("command") != entry["command"]]
    commands.append(entry)
    results_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=results_dir, prefix=f".{COMMAND_NAME}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump({"commands": commands}, f, indent=1, sort_keys=True)
    os.replace(tmp, results_dir / COMMAND_NAME)
    return results_dir / COMMAND_NAME


def rerun_overrides(entry: dict, results_dir: Path, out_dir: Path, extra: list[str]) -> list[str]:
    """The overrides that rerun ``entry`` into ``results_dir`` with its experiment's report (if
    it has one) in ``out_dir``; ``extra`` (say ``field=dvgo``, a sample of the sweep) after the
    sweep's own, so that they win."""
    from nvsbench.bench.config.catalog import experiment_report

    kept = [o for o in entry["overrides"] if _key(o) not in {_key(e) for e in extra}]
    out = [*kept, *extra, f"results_dir={results_dir}"]
    if experiment_report(entry.get("experiment")):  # its report, in the fresh folder too
        out.append(f"hydra.callbacks.report.out_dir={out_dir}")
    return out
