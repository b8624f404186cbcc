"""``nvs-perf``: speed of every field × integrator on this machine, as tables.

For each cell: training rays/s, ms per rendered 64×64 and 128×128 image, peak memory, parameter
count, density and colour evaluations per ray, and the FLOPs of one training step (counted by
``torch.utils.flop_counter``) against the machine's measured fp32 matmul GFLOP/s. Prints a
table and writes ``perf.csv`` and ``perf.md`` (a section the reports include).

    nvs-perf --fields nerf,plenoxels --integrators quadrature,ours_trapezoid -o reports
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from nvsbench.bench.data import rays_from_images
from nvsbench.bench.evaluate import render_batch
from nvsbench.bench.run import PeakMemory, resolve_device
from nvsbench.bench.train import make_optimizer, step_loss
from nvsbench.configs import CONFIG_DIR
from nvsbench.scenes.cameras import generate_rays, ray_aabb

ALL_FIELDS = "nerf,nerf_sh,nsvf,dvgo,plenoxels,ngp,ours_grid"
ALL_INTEGRATORS = "quadrature,hierarchical,ours_trapezoid,ours_unbiased,ours_hierarchical"
MATMUL_N = 2048  # square fp32 matmul used to measure the machine's peak
# Column formats of the markdown table: fixed decimals and thousands separators, never 7.23e+03.
PERF_FORMATS = {
    "train_rays_per_s": ",.0f",
    "render_ms_64": ",.1f",
    "render_ms_128": ",.1f",
    "peak_rss_mb": ",.0f",
    "params": ",.0f",
    "density_evals_per_ray": ".1f",
    "color_evals_per_ray": ".1f",
    "achieved_gflops": ".2f",
    "frac_of_matmul_peak": ".4f",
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
    """The markdown table, each number column in its :data:`PERF_FORMATS` format."""
    floatfmt = [PERF_FORMATS.get(c, "") for c in df.columns]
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


def measure_cell(
    field_name, integ_name, dataset, train_rays, *, steps, device, peak_gflops, overrides=()
):
    from torch.utils.flop_counter import FlopCounterMode

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "bench", overrides=[f"field={field_name}", f"integrator={integ_name}", *overrides]
        )
    torch.manual_seed(0)  # the same initial field every run (its opacity sets the work)
    field = instantiate(cfg.field.impl, aabb=np.asarray(dataset.aabb).tolist()).to(device)
    integrator = instantiate(cfg.integrator.impl)
    batch_rays = int(cfg.field.optim.batch_rays)
    gen = torch.Generator().manual_seed(0)
    opt = make_optimizer(field, float(cfg.field.optim.lr))
    step = train_step_fn(field, integrator, train_rays, batch_rays, opt, gen)
    with PeakMemory() as mem:
        for _ in range(2):  # warm-up
            step()
        with FlopCounterMode(display=False) as fc:
            out = step()
        flops = fc.get_total_flops()
        _sync(device)
        t0 = time.perf_counter()
        for _ in range(steps):
            out = step()
        _sync(device)
        dt = (time.perf_counter() - t0) / steps
        test = dataset.split("test")
        ms64 = image_ms(
            field, integrator, test.poses[0], test.focal * 64 / test.width, 64, dataset.aabb, device
        )
        ms128 = image_ms(
            field,
            integrator,
            test.poses[0],
            test.focal * 64 / test.width,
            128,
            dataset.aabb,
            device,
        )
    gflops = flops / dt / 1e9
    return {
        "field": field_name,
        "integrator": integ_name,
        "batch_rays": batch_rays,
        "train_rays_per_s": batch_rays / dt,
        "step_ms": 1000 * dt,
        "render_ms_64": ms64,
        "render_ms_128": ms128,
        "peak_rss_mb": mem.peak / 2**20,
        "params": sum(p.numel() for p in field.parameters()),
        "density_evals_per_ray": out.density_evals_per_ray,
        "color_evals_per_ray": out.color_evals_per_ray,
        "step_gflop": flops / 1e9,
        "achieved_gflops": gflops,
        "frac_of_matmul_peak": gflops / peak_gflops,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="nvs-perf", description=__doc__.splitlines()[0])
    ap.add_argument("--fields", default=ALL_FIELDS)
    ap.add_argument("--integrators", default=ALL_INTEGRATORS)
    ap.add_argument("--scene", default="lego_truck")
    ap.add_argument("--steps", type=int, default=10, help="timed training steps per cell")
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
    device = resolve_device(a.device)
    if a.threads:
        torch.set_num_threads(a.threads)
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
    rows = []
    for f in a.fields.split(","):
        for i in a.integrators.split(","):
            try:
                rows.append(
                    measure_cell(
                        f,
                        i,
                        dataset,
                        train_rays,
                        steps=a.steps,
                        device=device,
                        peak_gflops=peak,
                        overrides=a.set,
                    )
                )
            except Exception as e:  # report and go on: one broken cell must not hide the rest
                rows.append({"field": f, "integrator": i, "error": f"{type(e).__name__}: {e}"})
            print(pd.DataFrame(rows[-1:]).to_string(index=False, header=len(rows) == 1))
    df = pd.DataFrame(rows)
    a.out.mkdir(parents=True, exist_ok=True)
    df.to_csv(a.out / "perf.csv", index=False)
    cols = [
        c
        for c in [
            "field",
            "integrator",
            "train_rays_per_s",
            "render_ms_64",
            "render_ms_128",
            "peak_rss_mb",
            "params",
            "density_evals_per_ray",
            "color_evals_per_ray",
            "achieved_gflops",
            "frac_of_matmul_peak",
            "error",
        ]
        if c in df
    ]
    table = perf_table(df[cols])
    md = (
        f"## Performance (nvs-perf)\n\nScene `{a.scene}` (64×64 training rays), device "
        f"{device}, {torch.get_num_threads()} torch threads; fp32 matmul {MATMUL_N}² "
        f"measured at {peak:.1f} GFLOP/s. Training rays/s over {a.steps} steps after warm-up; "
        "render ms for one full view (rays missing the scene box are not rendered); "
        "achieved GFLOP/s = FLOPs of one training step (torch flop counter: matmuls, "
        "forward + backward) / step time. Fields are measured as initialised: pruning, "
        "occupancy updates and coarse-stage masks have not run yet, so empty-space skipping "
        "is not in these numbers (trained cells' speeds are in the sweep tables)."
        + (f" Overrides: `{' '.join(a.set)}`." if a.set else "")
        + "\n\n"
        + table
        + "\n"
    )
    (a.out / "perf.md").write_text(md)
    print(table)
    print(f"[nvs-perf] wrote {a.out / 'perf.csv'} and {a.out / 'perf.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
