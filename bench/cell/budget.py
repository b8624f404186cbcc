"""How many steps a cell trains: the budget's ``steps``, the field's schedule for the budget,
or, for a wall-time budget (``budget.wall_s``), steps calibrated from a reference record in
reference units (:mod:`nvsbench.bench.stats.cost`)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from nvsbench.bench.cell.resources import resolve_device
from nvsbench.bench.cell.threads import WAIT_ENV, waits_passively
from nvsbench.bench.records import results as R
from nvsbench.bench.stats import cost
from nvsbench.scenes import suite


def resolve_steps(cfg: DictConfig) -> int:
    """Training steps of this cell (see :func:`planned_steps`)."""
    return planned_steps(cfg)[0]


def planned_steps(cfg: DictConfig) -> tuple[int, dict | None]:
    """Training steps: ``budget.steps`` if set; for a wall-time budget (``budget.wall_s``) the
    steps calibrated from a reference record, returned with that record's summary
    (:func:`wall_time_steps`); else the field's schedule for this budget."""
    if cfg.budget.get("steps") is not None:
        return int(cfg.budget.steps), None
    if cfg.budget.get("wall_s") is not None:
        return wall_time_steps(cfg)
    per_field = cfg.field.get("steps") or {}
    if cfg.budget.name not in per_field:
        raise ValueError(
            f"field {cfg.field.name!r} has no step count for budget {cfg.budget.name!r}: add "
            f"'steps: {{{cfg.budget.name}: N}}' to configs/field/{cfg.field.name}.yaml or set "
            f"budget.steps=N"
        )
    return int(per_field[cfg.budget.name]), None


def wall_time_steps(cfg: DictConfig) -> tuple[int, dict]:
    """Steps that make this cell train for about ``budget.wall_s`` idle seconds, and their
    source.

    Equal wall time with each method's whole schedule (learning-rate decay, upsampling,
    pruning: all fractions of the step count) needs the step count up front, so it is scaled
    from the same cell's measured run at the reference budget. The reference is the ok record
    under ``budget.calibrate_from`` whose scene, field, integrator, seed and device equal this
    cell's and whose budget is ``budget.reference``. Its cost in reference units
    (:mod:`nvsbench.bench.stats.cost`) does not move with the load it ran under, so: target units =
    wall_s / idle reference seconds (the median over that folder's records at the same thread
    count, one constant for every cell), steps = round(ref_steps · target / ref_units). A
    reference record from before the cost model has only wall seconds: steps = round(ref_steps
    · wall_s / ref_train_s), with a warning that they carry the load of that run. The cell's
    own train_s and cost are recorded as measured, so any drift shows.
    """
    b = cfg.budget
    root = Path(str(b.get("calibrate_from") or ""))
    ref_budget = str(b.get("reference") or "")
    if not root.parts or not ref_budget:
        raise ValueError(
            "budget.wall_s needs budget.calibrate_from (a results dir of the "
            "equal-steps sweep) and budget.reference (its budget name)"
        )
    from nvsbench.bench.cell.run import identity_parts  # the keys a record's config keeps

    want = suite.location_free(identity_parts(OmegaConf.to_container(cfg, resolve=True)))
    device = resolve_device(cfg.device)
    records = calibration_records(root, str(cfg.scene.name))
    for rec in records:
        c = rec["config"]
        if (
            rec["status"] == R.STATUS_OK
            and c["budget"]["name"] == ref_budget
            and c["field"] == want["field"]
            and c["integrator"] == want["integrator"]
            and c["scene"] == want["scene"]
            and c["seed"] == want["seed"]
            and c["device"] == device
        ):
            ref_steps, ref_s = int(rec["train"]["steps_done"]), float(rec["timing"]["train_s"])
            source = {"record": rec["cell"], "steps": ref_steps, "train_s": ref_s}
            units = (rec.get("cost") or {}).get("ref_units")
            if not units or rec["cost"].get("reference") != cost.REFERENCE_NAME:
                print(
                    f"[nvs-bench] warning: budget.wall_s: reference record {rec['cell']} has no "
                    f"cost in {cost.REFERENCE_NAME} units (older record); scaling steps from "
                    "its wall seconds, which carry the load it ran under",
                    file=sys.stderr,
                )
                return max(1, round(ref_steps * float(b.wall_s) / ref_s)), source
            idle = idle_reference_seconds(records, device, rec["cost"]["threads"], b)
            target = float(b.wall_s) / idle
            steps = cost.equal_cost_steps(ref_steps, float(units), target)
            return steps, {
                **source,
                "ref_units": float(units),
                "target_units": target,
                "idle_reference_s": idle,
            }
    raise ValueError(
        f"budget.wall_s: no ok record of {cfg.field.name} x {cfg.integrator.name} "
        f"(n_color={cfg.integrator.get('n_color')}, seed={cfg.seed}, {device}) at budget "
        f"{ref_budget!r} under {root}/{cfg.scene.name}: run that sweep first (its "
        f"results_dir must be budget.calibrate_from) or set budget.steps=N"
    )


def calibration_records(root: Path, scene: str) -> list:
    """The records a calibration reads: ``root/SCENE`` of a results folder, or the records of
    SCENE in a report's reference records (``reports/equal_cost.records.json.gz``: a fresh
    clone calibrates from what the committed report measured, with no sweep run first)."""
    if root.is_file():
        from nvsbench.bench.records.reference import Unusable, load_side

        try:
            side = load_side(root)
        except Unusable as e:
            raise ValueError(f"budget.calibrate_from: {e}") from e
        return [r for r in side.records if str(r.get("scene")) == scene]
    return R.find_records(root / scene)[0] if root.exists() else []


def idle_reference_seconds(
    records: list[R.Record], device: str, threads: int, budget: DictConfig | None = None
) -> float:
    """Seconds per reference unit on an idle machine, one constant for a calibration folder.

    ``budget.idle_reference_ms`` when set: the reference's idle wall time at
    ``budget.idle_reference_threads`` (a property of a kind of machine, measured once on an idle
    one with ``nvs-perf --reference``; budget=equal_time gives this project's, so S seconds mean
    S idle seconds there and the steps follow the units alone, whatever the load). Records at
    another thread count whose workers slept (CPU unit clock) take it scaled by the reference's
    CPU time at their thread count over at its own, measured now (:func:`cost.thread_scaling`:
    CPU time holds under load), per thread: the idle seconds of a CPU-clock record are its CPU
    seconds per thread on an idle machine (docs/design.md §10). Without the constant: the median
    of the folder's ok records' ``cost.idle_reference_s`` on ``device`` at that thread count (the
    reference's CPU time per thread, which moves with the load they ran under). Records on the
    wall clock at more than one thread (workers spinning) have no such constant and are refused
    with the fix."""
    mine = [
        r
        for r in records
        if r["status"] == R.STATUS_OK
        and (r.get("cost") or {}).get("reference") == cost.REFERENCE_NAME
        and r["cost"].get("threads") == threads
        and r["config"].get("device") == device
    ]
    given = budget.get("idle_reference_ms") if budget is not None else None
    at = int(budget.get("idle_reference_threads") or 1) if given is not None else threads
    if given is not None and at == threads:
        return float(given) / 1000
    if threads != 1 and not all(r["cost"].get("clock") == cost.CLOCK_CPU for r in mine):
        raise ValueError(
            f"budget.wall_s at {threads} torch threads: the calibration records ran with "
            "spinning OpenMP workers (their unit clock is wall time), so their CPU time is no "
            "idle time: rerun them with OMP_WAIT_POLICY=PASSIVE (nvs-bench's default), or give "
            f"budget.idle_reference_ms and budget.idle_reference_threads={threads} (nvs-perf "
            f"--reference --threads {threads} on an idle machine), or use threads=1"
        )
    if given is not None:
        if not waits_passively():
            raise ValueError(
                f"budget.wall_s at {threads} torch threads scales budget.idle_reference_ms from "
                f"{at} thread(s) by the reference's CPU time, which spinning OpenMP workers "
                f"inflate: unset {WAIT_ENV} (or set it to PASSIVE), or give "
                f"budget.idle_reference_threads={threads} with its constant"
            )
        scale = cost.thread_scaling(at, threads, device)
        return float(given) / 1000 * scale * at / threads
    if not mine:
        raise ValueError(
            f"budget.wall_s: no ok record at {threads} torch threads on {device} carries a cost "
            "to take the idle reference from: give budget.idle_reference_ms"
        )
    return float(np.median([r["cost"]["idle_reference_s"] for r in mine]))
