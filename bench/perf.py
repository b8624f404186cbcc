"""``nvs-perf``: speed of every field × integrator on this machine, as tables.

For each cell: training rays/s, ms per rendered 64×64 and 128×128 image, peak memory, parameter
count, density and colour evaluations per ray, and the FLOPs of one training step (counted by
``torch.utils.flop_counter``) against the machine's measured fp32 matmul GFLOP/s. Prints a
table and writes ``perf.csv`` and ``perf.md`` (a section the reports include).

    nvs-perf --fields nerf,plenoxels --integrators quadrature,ours_trapezoid -o reports
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from nvsbench.bench import catalog, cost
from nvsbench.bench.compile import compile_for_training
from nvsbench.bench.data import rays_from_images
from nvsbench.bench.evaluate import render_batch
from nvsbench.bench.run import PeakMemory, resolve_device
from nvsbench.bench.train import make_optimizer, step_loss
from nvsbench.bench.verdicts import compare
from nvsbench.configs import CONFIG_DIR
from nvsbench.scenes.cameras import generate_rays, ray_aabb

# The defaults: what the sweeps' ${every:GROUP} runs (bench/catalog.py).
ALL_FIELDS = catalog.sweep("field")
ALL_INTEGRATORS = catalog.sweep("integrator")
MATMUL_N = 2048  # square fp32 matmul used to measure the machine's peak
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


def matmul_gflops(n: int = MATMUL_N, repeats: int = 10, device: str = "cpu") -> float:
    """Achieved fp32 GFLOP/s of an ``n × n`` matmul (best of ``repeats``)."""
    a = torch.randn(n, n, device=device)
    b = torch.randn(n, n, device=device)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        a @ b
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 / best / 1e9


def perf_table(df: pd.DataFrame) -> str:
    """The markdown table, each number column in its :data:`PERF_FORMATS` format (step ratios
    ``step_vs_*`` to 3 decimals)."""
    floatfmt = [".3f" if c.startswith("step_vs_") else PERF_FORMATS.get(c, "") for c in df.columns]
    return df.to_markdown(index=False, floatfmt=floatfmt, intfmt=",")


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def train_step_fn(field, integrator, data, batch_rays: int, opt, gen):
    def step():
        idx = torch.randint(len(data), (batch_rays,), generator=gen).to(data.near.device)
        b = data.index(idx)
        out = integrator.render(field, b.rays, b.near, b.far, train=True, generator=gen)
        loss, _ = step_loss(field, out, b.rgb)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return out

    return step


def image_ms(field, integrator, pose, focal_64: float, size: int, aabb, device) -> float:
    """ms to render one ``size × size`` view (focal scaled from the 64×64 dataset)."""
    focal = focal_64 * size / 64
    o, d = generate_rays(torch.as_tensor(pose), size, size, focal)
    o, d = o.reshape(-1, 3).to(device), d.reshape(-1, 3).to(device)
    near, far, _ = ray_aabb(o, d, torch.as_tensor(aabb, dtype=torch.float32, device=device))
    n = o.shape[0]
    from nvsbench.bench.data import RayBatch
    from nvsbench.methods.rays import Rays

    batch = RayBatch(
        Rays(o, d),
        near,
        far,
        torch.zeros(n, 3, device=device),
        torch.zeros(n, device=device),
        (1, size, size),
    )
    field.eval()
    render_batch(field, integrator, batch)  # warm-up
    _sync(device)
    t0 = time.perf_counter()
    render_batch(field, integrator, batch)
    _sync(device)
    field.train()
    return 1000 * (time.perf_counter() - t0)


def _compose(field_name, integ_name, overrides=()):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(
            "bench", overrides=[f"field={field_name}", f"integrator={integ_name}", *overrides]
        )


def warm_up_steps(cfg, warmup_steps: int, warmup_budget: str | None) -> int:
    """Training steps before timing: ``warmup_steps``, or the field's steps of ``warmup_budget``
    (``field.steps.<budget>``, the state a sweep at that budget ends in)."""
    if warmup_budget:
        steps = cfg.field.get("steps", {}).get(warmup_budget)
        if steps is None:
            raise ValueError(
                f"--warmup-budget {warmup_budget!r}: field {cfg.field.name} has no "
                f"steps.{warmup_budget}; choose one of {sorted(cfg.field.get('steps', {}))}"
            )
        return int(steps)
    return int(warmup_steps)


def prepare_cell(
    field_name,
    integ_name,
    dataset,
    train_rays,
    *,
    device,
    overrides=(),
    warmup_steps=0,
    warmup_budget=None,
    compiled=False,
):
    """A cell ready to time: its field (trained ``warmup`` steps first when asked, with the
    harness's loop and schedule, seed 0; compiled by :mod:`nvsbench.bench.compile` when
    ``compiled``), integrator, optimiser and a step closure."""
    cfg = _compose(field_name, integ_name, overrides)
    torch.manual_seed(0)  # the same initial field every run (its opacity sets the work)
    field = instantiate(cfg.field.impl, aabb=np.asarray(dataset.aabb).tolist()).to(device)
    integrator = instantiate(cfg.integrator.impl)
    batch_rays = int(cfg.field.optim.batch_rays)
    warm = warm_up_steps(cfg, warmup_steps, warmup_budget)
    if warm > 0:
        from nvsbench.bench.train import train_field

        lr_final = cfg.field.optim.get("lr_final")
        train_field(
            field,
            integrator,
            train_rays,
            steps=warm,
            batch_rays=batch_rays,
            lr=float(cfg.field.optim.lr),
            lr_final=None if lr_final is None else float(lr_final),
            seed=0,
            device=device,
        )
        field.train()
    compile_s = compile_for_training(
        field,
        integrator,
        train_rays,
        batch_rays=batch_rays,
        device=device,
        loss_fn=step_loss,
        enabled=compiled,
    )
    gen = torch.Generator().manual_seed(0)
    opt = make_optimizer(field, float(cfg.field.optim.lr))
    step = train_step_fn(field, integrator, train_rays, batch_rays, opt, gen)
    return {
        "field_name": field_name,
        "integ_name": integ_name,
        "field": field,
        "integrator": integrator,
        "batch_rays": batch_rays,
        "step": step,
        "warmup_steps": warm,
        "compiled": compiled,
        "compile_s": compile_s,
    }


def time_steps(step, steps: int, device) -> float:
    """Mean seconds of one call of ``step`` over ``steps`` calls."""
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    _sync(device)
    return (time.perf_counter() - t0) / steps


def measure_static(cell, dataset, *, device, render: bool = True) -> dict:
    """The per-cell figures that do not need interleaving: warm-up steps, FLOPs of one step,
    peak memory, render times (NaN unless ``render``), evaluations per ray."""
    from torch.utils.flop_counter import FlopCounterMode

    field, integrator, step = cell["field"], cell["integrator"], cell["step"]
    with PeakMemory() as mem:
        for _ in range(2):  # warm-up
            step()
        with FlopCounterMode(display=False) as fc:
            out = step()
        test = dataset.split("test")
        focal_64 = test.focal * 64 / test.width
        ms64 = ms128 = float("nan")
        if render:
            ms64 = image_ms(field, integrator, test.poses[0], focal_64, 64, dataset.aabb, device)
            ms128 = image_ms(field, integrator, test.poses[0], focal_64, 128, dataset.aabb, device)
    return {
        "render_ms_64": ms64,
        "render_ms_128": ms128,
        "peak_rss_mb": mem.peak / 2**20,
        "params": sum(p.numel() for p in field.parameters()),
        "density_evals_per_ray": out.density_evals_per_ray,
        "color_evals_per_ray": out.color_evals_per_ray,
        "flops": fc.get_total_flops(),
    }


def measure_cells(
    cells, dataset, *, steps, repeats, device, peak_gflops, render: bool = True, probe=None
) -> list[dict]:
    """Time every prepared cell: ``repeats`` rounds, each timing ``steps`` steps of every cell
    in turn (interleaved, so load from other processes hits all cells alike); a cell's step
    time is the median of its rounds. With ``probe`` (:class:`~nvsbench.bench.cost.
    ReferenceProbe`) the reference workload is timed right after each cell's steps, and each
    round's step is also expressed in reference units (``step_ref_units``: the mean over
    rounds, with a 95 % bootstrap interval, and ``step_idle_ms`` in idle milliseconds). One
    failing cell is reported, not fatal."""
    rows, live = [], []
    for c in cells:
        if "error" in c:  # it failed to prepare: keep that error
            continue
        try:
            c["static"] = measure_static(c, dataset, device=device, render=render)
            c["times"] = []
            live.append(c)
        except Exception as e:  # one broken cell must not hide the rest
            c["error"] = f"{type(e).__name__}: {e}"
    for _ in range(repeats):
        for c in live:
            if "error" in c:
                continue
            try:
                c["times"].append(time_steps(c["step"], steps, device))
                if probe is not None:
                    c.setdefault("refs", []).append(probe.sample())
            except Exception as e:
                c["error"] = f"{type(e).__name__}: {e}"
    # FLOPs are the same computation compiled or not; the flop counter sees only eager ops, so
    # a compiled cell takes its eager twin's count when the run has one.
    eager_flops = {
        (c["field_name"], c["integ_name"]): c["static"]["flops"]
        for c in live
        if not c.get("compiled") and "error" not in c
    }
    for c in cells:
        if c.get("compiled") and "static" in c:
            key = (c["field_name"], c["integ_name"])
            c["static"]["flops"] = eager_flops.get(key, c["static"]["flops"])
        row = {
            "field": c["field_name"],
            "integrator": c["integ_name"],
            "compiled": c.get("compiled", False),
        }
        if "error" in c:
            rows.append({**row, "error": c["error"]})
            continue
        st = c["static"]
        dt = float(np.median(c["times"]))
        gflops = st["flops"] / dt / 1e9
        rows.append(
            {
                **row,
                "warmup_steps": c["warmup_steps"],
                "compile_s": c["compile_s"],
                "batch_rays": c["batch_rays"],
                "train_rays_per_s": c["batch_rays"] / dt,
                "step_ms": 1000 * dt,
                "step_ms_spread": 1000 * (max(c["times"]) - min(c["times"])),
                "render_ms_64": st["render_ms_64"],
                "render_ms_128": st["render_ms_128"],
                "peak_rss_mb": st["peak_rss_mb"],
                "params": st["params"],
                "density_evals_per_ray": st["density_evals_per_ray"],
                "color_evals_per_ray": st["color_evals_per_ray"],
                "step_gflop": st["flops"] / 1e9,
                "achieved_gflops": gflops,
                "frac_of_matmul_peak": gflops / peak_gflops,
                **reference_columns(c["times"], c.get("refs")),
            }
        )
    return rows


def reference_columns(
    times: list[float], refs: list[tuple[float, float]] | None, threads: int | None = None
) -> dict:
    """A cell's step in reference units (bench.cost): per round, step seconds over the
    reference seconds sampled right after it; the mean over rounds, its 95 % bootstrap
    interval (``verdicts.compare`` against zero) and idle ms (units × the median reference CPU
    time per thread, at ``threads``, default torch's). Empty without reference samples."""
    if not refs:
        return {}
    units = np.array([t / r[0] for t, r in zip(times, refs, strict=True)])
    ci = compare(units, np.zeros_like(units))
    idle = cost.idle_reference_s([r[1] for r in refs], threads or torch.get_num_threads())
    return {
        "step_ref_units": ci.mean,
        "step_ref_units_ci": f"[{ci.low:.3g}, {ci.high:.3g}]",
        "step_idle_ms": 1000 * ci.mean * idle,
    }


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


def main(argv=None) -> int:
    """``nvs-perf``: 0, or 2 with one line for a misused argument (before any dataset or field
    is built)."""
    from nvsbench.bench.entry import ArgParser

    ap = ArgParser(prog="nvs-perf", description=__doc__.splitlines()[0])
    ap.add_argument("--fields", default=ALL_FIELDS)
    ap.add_argument("--integrators", default=ALL_INTEGRATORS)
    ap.add_argument("--scene", default="lego_truck")
    ap.add_argument("--steps", type=int, default=5, help="timed training steps per cell and round")
    ap.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="rounds over all cells (interleaved); a cell's step time is its median round",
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
        help="integrator whose step time each field's other cells are divided by",
    )
    ap.add_argument(
        "--compile",
        choices=["off", "on", "both"],
        default="off",
        help="torch.compile the fields (bench.compile) before timing; both: each cell twice",
    )
    ap.add_argument("--no-render", action="store_true", help="skip the full-view render timings")
    ap.add_argument(
        "--no-reference",
        action="store_true",
        help="skip the reference workload after each cell's round (bench.cost): no "
        "step_ref_units / step_idle_ms columns",
    )
    ap.add_argument(
        "--ab",
        default=None,
        metavar="REV",
        help="A/B instead of the tables: time the working tree against git revision REV "
        "(the first --fields / --integrators cell), interleaved rounds, paired ratio in "
        "reference units with its 95%% CI (bench/perf_ab.py)",
    )
    ap.add_argument("--device", default="auto")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--cache-dir", default=".cache/datasets")
    ap.add_argument("-o", "--out", type=Path, default=Path("reports"))
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="Hydra override applied to every cell, e.g. "
        "--set integrator.impl.n_density=32 (repeatable)",
    )
    a = ap.parse_args(argv)
    if not _arguments_ok(a):
        return 2
    device = resolve_device(a.device)
    if a.threads:
        torch.set_num_threads(a.threads)
    if a.ab:
        from nvsbench.bench.perf_ab import run_ab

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
    for f, i, comp in grid:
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


def _arguments_ok(a) -> bool:
    """``nvs-perf``'s arguments checked (the configs of every field and integrator asked for,
    with ``--set``, by the schema); False after a one-line error."""
    from hydra import compose, initialize_config_dir

    from nvsbench.bench import config_schema as S
    from nvsbench.bench.entry import hydra_message, refuse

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
        S.choice(*integrators, note="one of --integrators").check("--baseline", a.baseline)
        S.writable_dir("--cache-dir", a.cache_dir)
        S.writable_dir("--out", a.out)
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


if __name__ == "__main__":
    raise SystemExit(main())
