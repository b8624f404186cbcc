"""``nvs-perf``: speed of every field × integrator on this machine, as tables.

For each cell: training rays/s, ms per rendered 64×64 and 128×128 image, peak memory, parameter
count, density and colour evaluations per ray, and the FLOPs of one training step (counted by
``torch.utils.flop_counter``) against the machine's measured fp32 matmul GFLOP/s. Prints a
table and writes ``perf.csv`` and ``perf.md`` (a section the reports include).

    nvs-perf --fields nerf,plenoxels --integrators quadrature,ours_trapezoid -o reports
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
import torch
from hydra import compose, initialize_config_dir

from nvsbench.bench.cell.data import rays_from_images
from nvsbench.bench.cell.resources import resolve_device
from nvsbench.bench.config import catalog
from nvsbench.bench.perf.ab import AB_ROUNDS, ab_environment
from nvsbench.bench.perf.cells import (
    MATMUL_N,
    compose_cell,
    matmul_gflops,
    measure_cells,
    prepare_cell,
    reference_columns,
    time_steps,
    warm_up_steps,
)
from nvsbench.bench.stats import cost
from nvsbench.configs import CONFIG_DIR

# The defaults: what the sweeps' ${every:GROUP} runs (bench/config/catalog.py).
ALL_FIELDS = catalog.sweep("field")
ALL_INTEGRATORS = catalog.sweep("integrator")
# Rounds over all cells of the tables when --repeats is not given.
TABLE_ROUNDS = 3
# Column formats of the markdown table: fixed decimals and thousands separators, never 7.23e+03.
PERF_FORMATS = {
    "train_rays_per_s": ",.0f",
    "step_ms": ",.1f",
    "compile_s": ",.1f",
    "render_ms_64": ",.1f",
    "render_ms_128": ",.1f",
    "peak_rss_mb": ",.0f",
    "params": ",.0f",
    "density_evals_per_ray": ".1f",
    "color_evals_per_ray": ".1f",
    "achieved_gflops": ".2f",
    "frac_of_matmul_peak": ".4f",
    "step_ref_units": ".2f",
    "step_idle_ms": ",.1f",
}


def perf_table(df: pd.DataFrame) -> str:
    """The markdown table, each number column in its :data:`PERF_FORMATS` format (step ratios
    ``step_vs_*`` to 3 decimals)."""
    floatfmt = [".3f" if c.startswith("step_vs_") else PERF_FORMATS.get(c, "") for c in df.columns]
    return df.to_markdown(index=False, floatfmt=floatfmt, intfmt=",")


def add_step_ratio(df: pd.DataFrame, baseline: str) -> pd.DataFrame:
    """``step_vs_<baseline>``: each cell's step time over its field's ``baseline`` cell's (the
    same run, interleaved rounds)."""
    if "step_ms" not in df or baseline not in set(df["integrator"]):
        return df
    key = ["field", "compiled"] if "compiled" in df else ["field"]
    base = df[df["integrator"] == baseline].set_index(key)["step_ms"]
    ref = [base.get(tuple(k) if len(key) > 1 else k[0]) for k in df[key].itertuples(index=False)]
    df[f"step_vs_{baseline}"] = df["step_ms"] / pd.Series(ref, index=df.index, dtype=float)
    return df


def state_note(warmup_steps: int, warmup_budget: str | None) -> str:
    """The sentence that says which field state a table shows."""
    if warmup_budget:
        return (
            f"Fields are measured trained: each cell first runs its field's `{warmup_budget}` "
            "budget of steps (the harness's loop, schedule and seed 0), so pruning, occupancy "
            "updates and coarse-stage masks are in these numbers as a sweep at that budget "
            "ends."
        )
    if warmup_steps > 0:
        return (
            f"Fields are measured after {warmup_steps} warm-up training steps (the harness's "
            "loop and seed 0, schedules scaled to those steps), so pruning and occupancy "
            "updates that ran by then are in these numbers."
        )
    return (
        "Fields are measured as initialised: pruning, occupancy updates and coarse-stage "
        "masks have not run yet, so empty-space skipping is not in these numbers (use "
        "`--warmup-budget quick` for the trained state a sweep sees)."
    )


def untimed_pair(field: str, integrator: str, overrides=(), *, every: bool) -> str | None:
    """Why ``field`` × ``integrator`` is not timed, or None: a capability the field lacks, or,
    when a list is every method's, the sweep rule (the field's ``sweep_with``,
    bench/config/catalog.py). An image rasteriser is timed a training view a step."""
    try:
        cfg = compose_cell(field, integrator, overrides)
    except Exception:  # an unknown name: prepare_cell reports it
        return None
    why = catalog.pair_mismatch(cfg.field, cfg.integrator)
    if why is None and every:
        why = catalog.sweep_exclusion(cfg.field, cfg.integrator)
    return why


def parser():
    """``nvs-perf``'s command line (its help: ``nvsbench.bench.config.help.FRONT``)."""
    from nvsbench.bench.config.entry import ArgParser

    ap = ArgParser(
        prog="nvs-perf",
        description=__doc__.splitlines()[0],
        epilog="exit status: 0 done; 2 a misused argument; with --ab also 1 when a cell could "
        "not be timed on a side, and 3 when a cell of the working tree is slower than REV "
        "beyond its 95% interval (bench/perf/ab.py)",
    )
    ap.add_argument(
        "--fields",
        default=ALL_FIELDS,
        help="comma-separated field configs (configs/field/); default: every field a sweep runs",
    )
    ap.add_argument(
        "--integrators",
        default=ALL_INTEGRATORS,
        help="comma-separated integrator configs (configs/integrator/); default: every one",
    )
    ap.add_argument(
        "--scene",
        default="lego_truck",
        help="the scene config whose training rays are timed (default %(default)s)",
    )
    ap.add_argument("--steps", type=int, default=5, help="timed training steps per cell and round")
    ap.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="rounds over all cells (interleaved); a cell's step time is its median round "
        f"(default {TABLE_ROUNDS}; with --ab, rounds per cell, default {AB_ROUNDS})",
    )
    ap.add_argument(
        "--warmup-steps",
        type=int,
        default=0,
        help="train each field this many steps before timing (0: as initialised)",
    )
    ap.add_argument(
        "--warmup-budget",
        default=None,
        metavar="BUDGET",
        help="train each field its steps of this budget (e.g. quick) before timing: the state "
        "a sweep at that budget ends in (overrides --warmup-steps)",
    )
    ap.add_argument(
        "--baseline",
        default="quadrature",
        help="integrator whose step time each field's other cells are divided by (tables "
        "only: --ab ignores it)",
    )
    ap.add_argument(
        "--compile",
        choices=["off", "on", "both"],
        default="off",
        help="torch.compile the fields (bench.cell.compile) before timing; both: each cell twice",
    )
    ap.add_argument("--no-render", action="store_true", help="skip the full-view render timings")
    ap.add_argument(
        "--no-reference",
        action="store_true",
        help="skip the reference workload after each cell's round (bench.stats.cost): no "
        "step_ref_units / step_idle_ms columns",
    )
    ap.add_argument(
        "--reference",
        action="store_true",
        help="only time the reference workload (bench.stats.cost) at --threads and print its wall "
        "and CPU ms: on an idle machine, the budget.idle_reference_ms of budget=equal_time",
    )
    ap.add_argument(
        "--ab",
        default=None,
        metavar="REV",
        help="A/B instead of the tables: time the working tree against git revision REV, "
        "every --fields x --integrators cell, alternating rounds; one line per cell: the "
        "ratio working tree / REV of the step's wall seconds with its 95%% CI and the "
        "verdict (slower / faster / cannot tell), the ratio in reference units beside it "
        "(bench/perf/ab.py)",
    )
    ap.add_argument(
        "--ab-env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="with --ab: an environment variable REV's side runs with (repeatable), e.g. "
        "--ab HEAD --ab-env OMP_WAIT_POLICY=ACTIVE times one policy against the other",
    )
    ap.add_argument(
        "--device", default="auto", help="cpu, cuda or auto (cuda when present, else cpu)"
    )
    ap.add_argument(
        "--threads", type=int, default=None, help="torch threads (default: torch's own count)"
    )
    ap.add_argument(
        "--cache-dir",
        default=".cache/datasets",
        help="where generated datasets are kept (default %(default)s)",
    )
    ap.add_argument(
        "-o",
        "--out",
        type=Path,
        default=Path("reports"),
        help="folder for perf.csv and perf.md (default %(default)s)",
    )
    ap.add_argument("--overwrite", action="store_true", help="write over a perf.md git tracks")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="Hydra override applied to every cell, e.g. "
        "--set integrator.impl.n_density=32 (repeatable)",
    )
    return ap


def main(argv=None) -> int:
    """``nvs-perf``: 0, or 2 with one line for a misused argument (before any dataset or field
    is built)."""
    a = parser().parse_args(argv)
    if a.repeats is None:
        a.repeats = AB_ROUNDS if a.ab else TABLE_ROUNDS
    if not _arguments_ok(a):
        return 2
    device = resolve_device(a.device)
    if a.threads:
        torch.set_num_threads(a.threads)
    if a.reference:
        print(reference_line(cost.reference_timing(device)))
        return 0
    if a.ab:
        from nvsbench.bench.perf.ab import run_ab

        return run_ab(a, device)
    from nvsbench.scenes.generate import load_scene

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("bench", overrides=[f"scene={a.scene}"])
    dataset = load_scene(cfg.scene, a.cache_dir)
    tr = dataset.split("train")
    train_rays = rays_from_images(tr.images, tr.poses, tr.focal, dataset.aabb)
    train_rays = train_rays.index((train_rays.far > train_rays.near).nonzero()[:, 0]).to(device)
    peak = matmul_gflops(device=device)
    print(
        f"fp32 matmul {MATMUL_N}^2: {peak:.1f} GFLOP/s on {device}, "
        f"{torch.get_num_threads()} threads"
    )
    cells = []
    variants = {"off": [False], "on": [True], "both": [False, True]}[a.compile]
    grid = [
        (f, i, comp)
        for f in a.fields.split(",")
        for i in a.integrators.split(",")
        for comp in variants
    ]
    every = a.fields == ALL_FIELDS or a.integrators == ALL_INTEGRATORS
    for f, i, comp in grid:
        why = untimed_pair(f, i, a.set, every=every)
        if why is not None:  # the pair cannot run, or sweeps of every method leave it out
            print(f"nvs-perf: not timed: {f} x {i}: {why}")
            cells.append({"field_name": f, "integ_name": i, "compiled": comp, "error": why})
            continue
        try:
            cells.append(
                prepare_cell(
                    f,
                    i,
                    dataset,
                    train_rays,
                    device=device,
                    overrides=a.set,
                    warmup_steps=a.warmup_steps,
                    warmup_budget=a.warmup_budget,
                    compiled=comp,
                )
            )
        except Exception as e:  # report and go on: one broken cell must not hide the rest
            err = f"{type(e).__name__}: {e}"
            cells.append({"field_name": f, "integ_name": i, "compiled": comp, "error": err})
    rows = measure_cells(
        cells,
        dataset,
        steps=a.steps,
        repeats=a.repeats,
        device=device,
        peak_gflops=peak,
        render=not a.no_render,
        probe=None if a.no_reference else cost.ReferenceProbe(device),
    )
    # The matmul peak again after the cells: load from other processes shows as a change.
    peak_after = matmul_gflops(device=device)
    df = add_step_ratio(pd.DataFrame(rows), a.baseline)
    a.out.mkdir(parents=True, exist_ok=True)
    df.to_csv(a.out / "perf.csv", index=False)
    cols = [
        c
        for c in [
            "field",
            "integrator",
            "compiled",
            "compile_s",
            "train_rays_per_s",
            "step_ms",
            f"step_vs_{a.baseline}",
            "render_ms_64",
            "render_ms_128",
            "peak_rss_mb",
            "params",
            "density_evals_per_ray",
            "color_evals_per_ray",
            "achieved_gflops",
            "frac_of_matmul_peak",
            "step_ref_units",
            "step_ref_units_ci",
            "step_idle_ms",
            "error",
        ]
        if c in df
    ]
    table = perf_table(df[cols])
    md = (
        f"## Performance (nvs-perf)\n\nScene `{a.scene}` (64×64 training rays), device "
        f"{device}, {torch.get_num_threads()} torch threads; fp32 matmul {MATMUL_N}² "
        f"measured at {peak:.1f} GFLOP/s before the cells and {peak_after:.1f} after. "
        f"Step time: the median of {a.repeats} interleaved rounds of {a.steps} steps per cell "
        f"(after 2 untimed steps); `step_vs_{a.baseline}` divides it by the same field's "
        f"{a.baseline} step from the same rounds. Render ms for one full view (rays missing "
        "the scene box are not rendered); achieved GFLOP/s = FLOPs of one training step "
        "(torch flop counter: matmuls, forward + backward) / step time. `step_ref_units`: "
        f"each round's step over the reference workload (`{cost.REFERENCE_NAME}`) timed "
        "right after it, mean over rounds with its 95% bootstrap CI; `step_idle_ms` = "
        "units × the reference's median CPU time per thread (a figure that load sharing the "
        "cores does not move, docs/design.md §10). "
        + state_note(a.warmup_steps, a.warmup_budget)
        + (f" Overrides: `{' '.join(a.set)}`." if a.set else "")
        + "\n\n"
        + table
        + "\n"
    )
    (a.out / "perf.md").write_text(md)
    print(table)
    print(f"[nvs-perf] wrote {a.out / 'perf.csv'} and {a.out / 'perf.md'}")
    return 0


def reference_line(t: dict) -> str:
    """One line for ``nvs-perf --reference`` from
    :func:`~nvsbench.bench.stats.cost.reference_timing`."""
    load = "–" if t["load"] is None else f"{t['load']:.1f}"
    return (
        f"reference {cost.REFERENCE_NAME} on {t['device']} at {t['threads']} threads, "
        f"{t['samples']} samples: wall {t['wall_ms']:.2f} ms (median; 10-90 % "
        f"{t['wall_p10_ms']:.2f}-{t['wall_p90_ms']:.2f}), CPU {t['cpu_ms']:.2f} ms, load "
        f"{load}; on an idle machine: budget.idle_reference_ms={t['wall_ms']:.2f}"
    )


def _arguments_ok(a) -> bool:
    """``nvs-perf``'s arguments checked (the configs of every field and integrator asked for,
    with ``--set``, by the schema); False after a one-line error."""
    from hydra import compose, initialize_config_dir

    from nvsbench.bench.config import schema as S
    from nvsbench.bench.config.entry import hydra_message, refuse

    fields, integrators = a.fields.split(","), a.integrators.split(",")
    overrides: list[str] = []
    try:
        S.integer(1).check("--steps", a.steps)
        S.integer(1).check("--repeats", a.repeats)
        S.integer(0).check("--warmup-steps", a.warmup_steps)
        S.integer(1, null=True).check("--threads", a.threads)
        S.check_device(a.device, "--device")
        for key, names, group in (
            ("--fields", fields, "field"),
            ("--integrators", integrators, "integrator"),
            ("--scene", [a.scene], "scene"),
        ):
            for name in names:
                S.choice(*S.options(group), note=f"configs/{group}/").check(key, name)
        if not a.ab:  # A/B divides no cell by another
            S.choice(*integrators, note="one of --integrators").check("--baseline", a.baseline)
        S.writable_dir("--cache-dir", a.cache_dir)
        S.writable_dir("--out", a.out)
        if a.ab_env and not a.ab:
            raise S.ConfigError("--ab-env", a.ab_env[0], "applies to --ab only: add --ab REV")
        try:
            ab_environment(a.ab_env)
        except ValueError as e:
            raise S.ConfigError("--ab-env", a.ab_env, str(e).split(": ", 1)[1]) from None
        from nvsbench.bench.report.overwrite import check_overwrite

        if not (a.ab or a.reference):  # those write no table
            check_overwrite("--out", [a.out / "perf.md", a.out / "perf.csv"], a.overwrite)
        # Each field with the first integrator, and the first field with each integrator.
        pairs = [(f, integrators[0]) for f in fields] + [(fields[0], i) for i in integrators[1:]]
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            for f, i in pairs:
                overrides = [f"scene={a.scene}", f"field={f}", f"integrator={i}", *a.set]
                cfg = compose("bench", overrides=overrides)
                S.check_cell_groups(S.resolved(cfg))
                steps = cfg.field.get("steps") or {}
                if a.warmup_budget and a.warmup_budget not in steps:
                    raise S.ConfigError(
                        "--warmup-budget",
                        a.warmup_budget,
                        f"field {f} has no steps.{a.warmup_budget}; choose one of "
                        + ", ".join(steps),
                    )
    except S.ConfigError as e:
        refuse("nvs-perf", e)
        return False
    except Exception as e:  # Hydra's errors for a --set override, in one line
        print(f"nvs-perf: {hydra_message(e, overrides, 'bench')}", file=sys.stderr)
        return False
    return True


# The interface other code uses: the A/B worker (bench/perf/ab.py) prepares and times its cell
# through ``perf.prepare_cell`` / ``perf.time_steps``, in this tree and in older revisions alike.
__all__ = [
    "ALL_FIELDS",
    "ALL_INTEGRATORS",
    "PERF_FORMATS",
    "add_step_ratio",
    "main",
    "measure_cells",
    "perf_table",
    "prepare_cell",
    "reference_columns",
    "state_note",
    "time_steps",
    "warm_up_steps",
]


if __name__ == "__main__":
    raise SystemExit(main())
