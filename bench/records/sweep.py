"""Outcomes of the cells of a run or sweep, the closing summary, and the exit status.

Every ``nvs-bench`` job ends with one :class:`Outcome` (ok / failed / skipped) written as
``nvs_outcome.json`` into its Hydra job folder. Jobs may run in this process (basic launcher),
in worker processes (joblib) or in other processes altogether (submitit), so the summary at the
end of a multirun is read back from those files by :class:`SweepSummary`, a Hydra callback that
runs in the launching process. The verdict is kept in :data:`STATE` (this module is never run as
``__main__``, so the console script and the callback see the same object) and
``nvs-bench``'s ``main`` exits non-zero when any cell failed.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

OUTCOME_NAME = "nvs_outcome.json"
OK, FAILED, SKIPPED = "ok", "failed", "skipped"
# Reasons a sweep leaves a field x integrator pair out (bench/config/catalog.py): in a
# multirun one summary line counts them and this file in the sweep's folder lists them.
INCOMPATIBLE, NOT_IN_SWEEP = "incompatible", "not in this sweep"
PAIR_SKIPS = (INCOMPATIBLE, NOT_IN_SWEEP)
SKIPPED_PAIRS_NAME = "skipped_pairs.txt"


@dataclass
class Outcome:
    """How one job ended."""

    cell: str  # the cell's folder name (or the job's overrides when it never got one)
    status: str  # OK | FAILED | SKIPPED
    error: str = ""  # FAILED: the error's first line
    reason: str = ""  # SKIPPED: why (done, claimed by another worker)
    record: str = ""  # path of the cell's result.json, when there is one


@dataclass
class State:
    """Failures seen by this process: cells run in it, or counted by the sweep's summary."""

    failed: list[Outcome] = field(default_factory=list)


STATE = State()


def first_line(text: str) -> str:
    """An error message's first line: stderr gets one line per failure, the record the rest."""
    lines = str(text).strip().splitlines()
    return lines[0] if lines else ""


def job_dir() -> Path | None:
    """This job's Hydra output folder, or None outside a Hydra job."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return None
    return Path(HydraConfig.get().runtime.output_dir)


def is_multirun() -> bool:
    """Whether this job is one of a Hydra multirun (``-m``)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def report(outcome: Outcome) -> None:
    """Record how this job ended: in :data:`STATE` and in the job folder's outcome file."""
    if outcome.status == FAILED:
        STATE.failed.append(outcome)
    folder = job_dir()
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / OUTCOME_NAME).write_text(json.dumps(asdict(outcome), indent=2))


def collect(sweep_dir: Path) -> tuple[list[Outcome], list[Path]]:
    """The outcomes under a multirun folder (one per job subfolder), and the job folders that
    have none (a job that crashed or was killed before it could write one)."""
    outcomes, missing = [], []
    for job in sorted(p for p in Path(sweep_dir).iterdir() if (p / ".hydra").is_dir()):
        path = job / OUTCOME_NAME
        if path.exists():
            outcomes.append(Outcome(**json.loads(path.read_text())))
        else:
            missing.append(job)
    return outcomes, missing


def pair_skips(outcomes: list[Outcome]) -> list[Outcome]:
    """The outcomes of pairs the sweep left out (:data:`PAIR_SKIPS`), not of skipped cells."""
    return [o for o in outcomes if o.status == SKIPPED and o.reason.split(":")[0] in PAIR_SKIPS]


def skipped_pairs_text(outcomes: list[Outcome]) -> str:
    """:data:`SKIPPED_PAIRS_NAME`'s text: one line per pair left out, with the reason."""
    return "".join(f"{o.cell}: {o.reason}\n" for o in pair_skips(outcomes))


def summary_lines(
    outcomes: list[Outcome], missing: list[Path], pairs_file: Path | None = None
) -> list[str]:
    """The closing summary: counts; the pairs left out in one line (how many, why, and where
    ``pairs_file`` lists them); then one line per failed cell with its error."""
    n = {s: sum(o.status == s for o in outcomes) for s in (OK, FAILED, SKIPPED)}
    head = (
        f"[nvs-bench] summary: {n[OK]} ok, {n[FAILED] + len(missing)} failed, {n[SKIPPED]} skipped"
    )
    lines = [head]
    pairs = pair_skips(outcomes)
    if pairs:
        why = Counter(o.reason.split(":")[0] for o in pairs)
        where = f"listed in {pairs_file}" if pairs_file is not None else "not listed"
        lines.append(
            f"[nvs-bench]   {len(pairs)} pair{'s' * (len(pairs) != 1)} left out ("
            + ", ".join(f"{k}: {why[k]}" for k in PAIR_SKIPS if why[k])
            + f"), {where} (verbose=true prints each)"
        )
    lines += [f"[nvs-bench]   FAILED {o.cell}: {o.error}" for o in outcomes if o.status == FAILED]
    lines += [f"[nvs-bench]   FAILED job {p.name}: no outcome written ({p})" for p in missing]
    return lines


class SweepSummary:
    """Hydra callback: after every job of a multirun, print the summary and remember failures
    (``nvs-bench`` then exits 1)."""

    def on_multirun_end(self, config, **kwargs) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        outcomes, missing = collect(sweep_dir) if sweep_dir.is_dir() else ([], [])
        # The files are the truth for every launcher; in-process jobs also reported to STATE.
        STATE.failed = [o for o in outcomes if o.status == FAILED]
        STATE.failed += [Outcome(p.name, FAILED, "no outcome written") for p in missing]
        pairs_file = None
        if pair_skips(outcomes):
            pairs_file = sweep_dir / SKIPPED_PAIRS_NAME
            pairs_file.write_text(skipped_pairs_text(outcomes))
        out = sys.stderr if STATE.failed else sys.stdout
        print("\n".join(summary_lines(outcomes, missing, pairs_file)), file=out, flush=True)
        keep_command(config)

    # Hydra calls these too; nothing to do.
    def on_run_start(self, config, **kwargs): ...
    def on_run_end(self, config, **kwargs): ...
    def on_multirun_start(self, config, **kwargs): ...
    def on_job_start(self, config, **kwargs): ...
    def on_job_end(self, config, job_return, **kwargs): ...


def keep_command(config) -> None:
    """Add the multirun's command to its results folder (the report callback does so too; the
    first one writes it): what ``nvs-report reproduce`` reruns."""
    from nvsbench.bench.records.command import record_command, sweep_entry

    results_dir = config.get("results_dir")
    if not results_dir or not Path(str(results_dir)).is_dir():
        return
    try:
        record_command(Path(str(results_dir)), sweep_entry(config))
    except Exception as e:  # noqa: BLE001 - a summary never fails a sweep that ran
        print(f"[nvs-bench] the sweep's command was not recorded: {e}", file=sys.stderr)


def exit_status() -> int:
    """0 when no cell failed, else 1."""
    return 1 if STATE.failed else 0
