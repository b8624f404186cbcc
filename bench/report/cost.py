"""The report's cost section: what each configuration paid, in reference units, with intervals.

Per scene, from the records' anytime curves and their reference samples (bench.stats.cost): each
configuration's cost to reach a PSNR target every configuration reaches, its PSNR at the cost
every configuration spent, and for each pair (integrators on one field, fields on one
integrator) the speed-up of A over B (B's cost to the target over A's) with a 95 % interval
from a two-level bootstrap: seeds resampled as pairs, and each cell's cost drawn from its own
timing replicates (its reference samples resampled,
:func:`~nvsbench.bench.stats.cost.cost_replicates`).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd

from nvsbench.bench.records.results import STATUS_OK
from nvsbench.bench.report.tables import fold
from nvsbench.bench.stats import cost
from nvsbench.bench.stats.verdicts import (
    BETTER,
    BOOTSTRAP_SEED,
    CONFIDENCE,
    WORSE,
    mean_pm_std,
    method_pairs,
    pairs_table,
)

FASTER, SLOWER, NO_DIFFERENCE = "faster", "slower", "no significant difference"
# Fewer seeds than this: the interval would hold timing noise only, not the run-to-run spread
# of what a method does (its pruning, its curve), so no verdict is called.
MIN_SEEDS = 3
N_RESAMPLES = 2000  # outer bootstrap draws
N_REPLICATES = 200  # timing replicates per cell
TARGET_STEP_DB = 0.5  # the PSNR target is rounded down to a multiple of this


def cost_cells(records: list[dict]) -> pd.DataFrame:
    """One row per ok record whose curve carries reference units: its key, curve and cost."""
    rows = []
    for r in records:
        curve = r.get("curve") or []
        if r.get("status") != STATUS_OK or not curve or "ref_units" not in curve[-1]:
            continue
        timing, c = r.get("timing", {}), r.get("cost", {})
        rows.append(
            {
                "scene": r.get("scene"),
                "field": r.get("field"),
                "integrator": r.get("integrator"),
                "n_color": (r.get("config", {}).get("integrator") or {}).get("n_color"),
                "seed": r.get("seed"),
                "curve": curve,
                "samples": c.get("samples") or [],
                "clock": c.get("clock", cost.CLOCK_WALL),
                "threads": c.get("threads", 1),
                "idle_reference_s": c.get("idle_reference_s", np.nan),
                "ref_units": c.get("ref_units", curve[-1]["ref_units"]),
                "train_s": timing.get("train_s", np.nan),
                "cpu_s": timing.get("cpu_s", np.nan),
                "load": timing.get("load_end"),
                "flops": (r.get("train") or {}).get("flops_per_step"),
            }
        )
    cells = pd.DataFrame(rows)
    if not cells.empty:
        cells["idle_s"] = idle_seconds(cells)
    return cells


def idle_seconds(cells: pd.DataFrame) -> pd.Series:
    """Idle seconds of each cell: its reference units × one constant for the whole report, the
    median idle reference seconds of its cells at one torch thread, so that idle seconds keep
    the units' ratios (a per-cell constant would carry each cell's load: the reference's CPU
    time grows under heavy load, a cache cold after each context switch). NaN at more threads,
    where CPU time per thread is no idle wall time (spin-waiting; docs/design.md §10)."""
    one = cells.threads == 1
    ref = cells.idle_reference_s[one].dropna()
    if ref.empty:
        return pd.Series(np.nan, index=cells.index)
    return cells.ref_units.where(one) * float(np.median(ref))


def clock_time(point: dict, clock: str) -> float:
    """A curve point's position on the unit clock (CPU or wall training seconds)."""
    return float(point["cpu_s"] if clock == cost.CLOCK_CPU else point["train_s"])


def psnr_target(cells: pd.DataFrame) -> float:
    """The highest PSNR (a multiple of ``TARGET_STEP_DB``) every cell's curve reaches."""
    best = min(max(p["psnr"] for p in c if math.isfinite(p["psnr"])) for c in cells.curve)
    return TARGET_STEP_DB * math.floor(best / TARGET_STEP_DB)


def target_replicates(row, target: float, rng: np.random.Generator) -> np.ndarray | None:
    """``[N_REPLICATES]`` timing replicates of one cell's cost to ``target`` (None: never)."""
    hit = [p for p in row.curve if math.isfinite(p["psnr"]) and p["psnr"] >= target]
    if not hit:
        return None
    if not row.samples:
        return np.full(N_REPLICATES, float(hit[0]["ref_units"]))
    t = [clock_time(hit[0], row.clock)]
    return cost.cost_replicates(t, row.samples, N_REPLICATES, rng, row.clock)[:, 0]


def psnr_at_cost_replicates(row, level: float, rng: np.random.Generator) -> np.ndarray:
    """``[N_REPLICATES]`` replicates of one cell's PSNR at ``level`` reference units: for each
    timing replicate of its checkpoints' costs, the PSNR read off the curve at the level
    (:func:`~nvsbench.bench.stats.cost.psnr_at_cost`: linear between checkpoints; the last one when
    the replicate ended short of the level, as the cell that spent the least does by timing
    noise; NaN when even the first checkpoint lies beyond)."""
    psnr = np.array([p["psnr"] for p in row.curve], dtype=float)
    if row.samples:
        t = [clock_time(p, row.clock) for p in row.curve]
        reps = cost.cost_replicates(t, row.samples, N_REPLICATES, rng, row.clock)
    else:
        reps = np.tile([p["ref_units"] for p in row.curve], (N_REPLICATES, 1))
    out = np.array([np.interp(level, r, psnr) for r in reps])
    return np.where(reps[:, 0] <= level, out, np.nan)


def paired_bootstrap(a: dict, b: dict, stat) -> tuple[np.ndarray, int]:
    """``[N_RESAMPLES]`` draws of ``stat(A replicates, B replicates)`` (``[N_RESAMPLES, n]``
    each, reduced over the last axis) with the seeds both share resampled as pairs and one
    timing replicate drawn per cell; ``a``, ``b``: ``{seed: [N_REPLICATES] replicates}``.
    Returns the draws and the number of seeds."""
    seeds = sorted(set(a) & set(b))
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    n = len(seeds)
    ra = np.stack([a[s] for s in seeds])  # [n, R]
    rb = np.stack([b[s] for s in seeds])
    pick = rng.integers(n, size=(N_RESAMPLES, n))
    ia = rng.integers(ra.shape[1], size=(N_RESAMPLES, n))
    ib = rng.integers(rb.shape[1], size=(N_RESAMPLES, n))
    return stat(ra[pick, ia], rb[pick, ib]), n


def speed_up(a: dict, b: dict) -> tuple[float, float, float, int]:
    """Speed-up of A over B (geometric mean over seeds of B's cost / A's) and its bootstrap
    interval. ``a``, ``b``: ``{seed: [N_REPLICATES] cost replicates}``; the point estimate uses
    each cell's median replicate. Returns ``(ratio, low, high, n_seeds)``."""
    seeds = sorted(set(a) & set(b))
    log_ratio = np.array([np.log(np.median(b[s])) - np.log(np.median(a[s])) for s in seeds])
    ratio = float(np.exp(log_ratio.mean()))
    draws, n = paired_bootstrap(a, b, lambda ra, rb: np.mean(np.log(rb) - np.log(ra), axis=-1))
    tail = (1 - CONFIDENCE) / 2
    low, high = np.exp(np.quantile(draws, [tail, 1 - tail]))
    return ratio, float(low), float(high), n


def interval_verdict(low: float, high: float, n: int, null: float, above: str, below: str) -> str:
    """``above`` when the interval lies above ``null``, ``below`` when under it, else no
    significant difference; "too few seeds" below :data:`MIN_SEEDS`."""
    if n < MIN_SEEDS:
        return f"too few seeds ({n} < {MIN_SEEDS})"
    if low > null:
        return above
    if high < null:
        return below
    return NO_DIFFERENCE


def speed_verdict(low: float, high: float, n: int) -> str:
    return interval_verdict(low, high, n, 1.0, FASTER, SLOWER)


def psnr_difference(a: dict, b: dict) -> tuple[float, float, float, int]:
    """Mean over seeds of A's PSNR − B's at equal cost and its bootstrap interval (NaN
    replicates, a checkpoint beyond the level, are left out of a draw's mean); ``a``, ``b`` as
    in :func:`speed_up`. Returns ``(delta, low, high, n_seeds)``."""
    seeds = sorted(set(a) & set(b))
    with warnings.catch_warnings():  # all-NaN slices (every checkpoint beyond) stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        delta = float(np.nanmean([np.nanmedian(a[s]) - np.nanmedian(b[s]) for s in seeds]))
        draws, n = paired_bootstrap(a, b, lambda ra, rb: np.nanmean(ra - rb, axis=-1))
        tail = (1 - CONFIDENCE) / 2
        low, high = np.nanquantile(draws, [tail, 1 - tail])
    return delta, float(low), float(high), n


def psnr_verdict(low: float, high: float, n: int) -> str:
    return interval_verdict(low, high, n, 0.0, BETTER, WORSE)


def _mean(values, fmt: str) -> str:
    """``mean ± std`` of the finite values; "–" when a record predates the figure."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    return mean_pm_std(v, fmt) if len(v) == len(values) and v else "–"


def config_table(cells: pd.DataFrame, keys: list[str], target: float, equal: float) -> str:
    rows = []
    for key, g in cells.groupby(keys, dropna=False):
        row = dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True))
        row["seeds"] = len(g)
        row["ref units"] = _mean(list(g.ref_units), ",.0f")
        row["idle s"] = _mean(list(g.idle_s), ".1f")
        row["wall s"] = _mean(list(g.train_s), ".1f")
        row["CPU s"] = _mean(list(g.cpu_s), ".1f")
        row["load"] = _mean(list(g.load), ".1f")
        row["GFLOP/step"] = _mean([None if f is None else f / 1e9 for f in g.flops], ".3g")
        reach = [cost.cost_to_target(c, target) for c in g.curve]
        row[f"ref units to {target:g} dB"] = (
            "not reached" if None in reach else mean_pm_std(reach, ",.0f")
        )
        row["95% CI"] = "–" if None in reach else target_interval(g, target)
        at = [cost.psnr_at_cost(c, equal) for c in g.curve]
        row[f"PSNR at {equal:,.0f} units"] = (
            "before first checkpoint" if None in at else mean_pm_std(at)
        )
        rows.append(row)
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)


def target_interval(g: pd.DataFrame, target: float) -> str:
    """95 % interval of a configuration's mean cost to ``target`` over its seeds (resampled)
    and each seed's timing replicates (one drawn per seed and draw); one seed: timing only."""
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    reps = np.stack([target_replicates(row, target, rng) for row in g.itertuples()])  # [n, R]
    n = reps.shape[0]
    pick = rng.integers(n, size=(N_RESAMPLES, n))
    draws = reps[pick, rng.integers(reps.shape[1], size=(N_RESAMPLES, n))].mean(axis=-1)
    tail = (1 - CONFIDENCE) / 2
    low, high = np.quantile(draws, [tail, 1 - tail])
    return f"[{low:,.0f}, {high:,.0f}]"


def _pair_rows(cells: pd.DataFrame, replicates, compare) -> list[dict]:
    """One row per :func:`~nvsbench.bench.stats.verdicts.method_pairs` pair whose cells share a
    seed: ``replicates(row, rng)`` gives a cell's replicates (None: left out), ``compare(a, b)``
    the row's columns from both sides' ``{seed: replicates}``."""
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    reps: dict = {}
    for row in cells.itertuples():
        r = replicates(row, rng)
        if r is not None:
            reps.setdefault((row.field, row.integrator), {})[row.seed] = r
    rows = []
    for same, value, a_name, b_name, _ in method_pairs(cells):
        ka, kb = ((value, a_name), (value, b_name))
        if same == "integrator":
            ka, kb = (a_name, value), (b_name, value)
        a, b = reps.get(ka, {}), reps.get(kb, {})
        if set(a) & set(b):
            rows.append({same: value, "A": a_name, "B": b_name, **compare(a, b)})
    return rows


def speed_up_table(cells: pd.DataFrame, target: float) -> str | None:
    def compare(a, b):
        ratio, low, high, n = speed_up(a, b)
        return {
            "seeds": n,
            "speed-up A over B": f"{ratio:.2f}×",
            "95% CI": f"[{low:.2f}, {high:.2f}]",
            "A is": speed_verdict(low, high, n),
        }

    return pairs_table(
        _pair_rows(cells, lambda row, rng: target_replicates(row, target, rng), compare)
    )


def equal_cost_table(cells: pd.DataFrame, level: float) -> str | None:
    def compare(a, b):
        delta, low, high, n = psnr_difference(a, b)
        if not math.isfinite(delta):
            return {"seeds": n, "A is": "a checkpoint before the equal cost is missing"}
        return {
            "seeds": n,
            "ΔPSNR A − B (dB)": f"{delta:+.2f}",
            "95% CI": f"[{low:+.2f}, {high:+.2f}]",
            "A is": psnr_verdict(low, high, n),
        }

    return pairs_table(
        _pair_rows(cells, lambda row, rng: psnr_at_cost_replicates(row, level, rng), compare)
    )


def cost_section(records: list[dict]) -> list[str]:
    """The ``## Cost`` section's markdown lines, or none when no record carries costs."""
    cells = cost_cells(records)
    if cells.empty:
        return []
    lines = [
        "## Cost (reference units, 95% CI)",
        "",
        f"Cost in reference units: training seconds over the time of a fixed reference "
        f"workload (`{cost.REFERENCE_NAME}`) sampled every {cost.PROBE_INTERVAL_S:g} training "
        "seconds beside training (rolling median of 5 samples), both on process CPU time at one "
        "torch thread and on wall time at more, so load that slows both cancels; idle s = units "
        "× the median reference CPU time of the report's one-thread cells (else –: spin-waiting "
        "threads make CPU time no measure); load: the 1-minute load average when training "
        "ended; GFLOP/step: one training step's FLOPs (torch's counter: matmul-like ops). The "
        "95% CI of the cost to the target: over seeds and each cell's timing replicates. "
        "Speed-up of A over B = B's cost to the target / A's (geometric mean over seeds); "
        "ΔPSNR at equal cost: A's PSNR − B's at the equal cost, read off each curve (linear "
        "between checkpoints), mean over seeds; 95% intervals from a bootstrap over seeds "
        "(paired) and over each cell's timing replicates; verdicts need at least "
        f"{MIN_SEEDS} seeds.",
        "",
    ]
    swept = cells.groupby(["field", "integrator"]).n_color.nunique().max() > 1
    keys = ["field", "integrator"] + (["n_color"] if swept else [])
    for scene, g in cells.groupby("scene"):
        target = psnr_target(g)
        equal = float(min(c[-1]["ref_units"] for c in g.curve))
        lines += [
            f"Scene `{scene}`: target {target:g} dB (the best every cell's curve reaches), "
            f"equal cost {equal:,.0f} units (the least any cell spent).",
            "",
            *fold(config_table(g, keys, target, equal), "Cost per configuration"),
        ]
        most = int(g.groupby(keys, dropna=False).seed.nunique().max())
        if most < MIN_SEEDS:  # every pair's verdict would be "too few seeds": one line instead
            lines += [
                f"Speed-ups and PSNR at equal cost: no verdict, each configuration ran {most} "
                f"seed{'s' if most > 1 else ''} (a verdict needs {MIN_SEEDS}): rerun with "
                "`seed=0,1,2`.",
                "",
            ]
            continue
        for n_color, part in g.groupby("n_color", dropna=False) if swept else [(None, g)]:
            tag = f", n_color={n_color}" if swept else ""
            t = speed_up_table(part, target)
            if t:
                lines += [f"Speed-ups to {target:g} dB{tag}:", "", *fold(t, "Every pair")]
            t = equal_cost_table(part, equal)
            if t:
                head = f"PSNR at equal cost ({equal:,.0f} units){tag}:"
                lines += [head, "", *fold(t, "Every pair")]
    return lines
