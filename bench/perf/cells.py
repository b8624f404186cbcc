"""``nvs-perf``'s cells: each field × integrator prepared to time (composed, seeded, optionally
trained and compiled, with a training-step closure), then timed in interleaved rounds, with the
machine's fp32 matmul peak, FLOPs of one step, render times, peak memory and the step in
reference units (:mod:`nvsbench.bench.stats.cost`)."""

from __future__ import annotations

import time

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from nvsbench.bench.cell.compile import compile_for_training
from nvsbench.bench.cell.evaluate import render_batch
from nvsbench.bench.cell.resources import PeakMemory
from nvsbench.bench.cell.train import make_optimizer, step_loss
from nvsbench.bench.stats import cost
from nvsbench.bench.stats.verdicts import compare
from nvsbench.configs import CONFIG_DIR
from nvsbench.scenes.cameras import generate_rays, ray_aabb

MATMUL_N = 2048  # square fp32 matmul used to measure the machine's peak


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


def image_step_fn(field, integrator, views, opt, gen, device):
    """A training step of an integrator that draws whole images (the rasteriser): one training
    view drawn with ``gen``, rendered, its loss, backward and the optimiser's step, the
    harness's own :func:`~nvsbench.bench.cell.train.batch_loss` (density control, which runs
    between steps, is not in it)."""
    from nvsbench.bench.cell.train import batch_loss

    def step():
        loss, _, out = batch_loss(field, integrator, views, 0, gen, device)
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
    from nvsbench.bench.cell.data import CameraSet, RayBatch
    from nvsbench.methods.rays import Rays

    # the view's camera and pixels too: an integrator that draws whole images needs them
    camera = CameraSet(torch.as_tensor(pose, dtype=torch.float32)[None], float(focal), size, size)
    batch = RayBatch(
        Rays(o, d),
        near,
        far,
        torch.zeros(n, 3, device=device),
        torch.zeros(n, device=device),
        (1, size, size),
        camera.to(device),
        torch.arange(n, device=device),
    )
    field.eval()
    render_batch(field, integrator, batch)  # warm-up
    _sync(device)
    t0 = time.perf_counter()
    render_batch(field, integrator, batch)
    _sync(device)
    field.train()
    return 1000 * (time.perf_counter() - t0)


def compose_cell(field_name, integ_name, overrides=()):
    """The composed config of one field × integrator (with ``overrides``)."""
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
    harness's loop and schedule, seed 0; compiled by :mod:`nvsbench.bench.cell.compile` when
    ``compiled``), integrator, optimiser and a step closure."""
    cfg = compose_cell(field_name, integ_name, overrides)
    torch.manual_seed(0)  # the same initial field every run (its opacity sets the work)
    field = instantiate(cfg.field.impl, aabb=np.asarray(dataset.aabb).tolist()).to(device)
    integrator = instantiate(cfg.integrator.impl)
    batch_rays = int(cfg.field.optim.batch_rays)
    warm = warm_up_steps(cfg, warmup_steps, warmup_budget)
    if warm > 0:
        from nvsbench.bench.cell.train import train_field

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
    if getattr(integrator, "renders_images", False):  # a step is one whole training view
        from nvsbench.bench.cell.data import rays_from_images

        tr = dataset.split("train")
        views = rays_from_images(tr.images, tr.poses, tr.focal, dataset.aabb).to(device)
        batch_rays = int(tr.height * tr.width)  # its rays: every pixel of the view
        step = image_step_fn(field, integrator, views, opt, gen, device)
    else:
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
    time is the median of its rounds. With ``probe`` (:class:`~nvsbench.bench.stats.cost.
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
    """A cell's step in reference units (bench.stats.cost): per round, step seconds over the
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
