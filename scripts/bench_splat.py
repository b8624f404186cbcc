"""Step time of the ``splat`` integrator, torch route against the compiled (numba) backend.

Synthetic Gaussians (random means in the object's box, scales of a few pixels, random
opacities and degree-3 SH) seen by a camera of the generated scenes' rig (distance, field of
view, resolution from configs/scene/NAME.yaml), so no dataset is generated. Two clocks per
backend: the render's forward and backward (loss = the rendered colour, opacity and depth
against fixed targets), and a whole training step (render on white, the field's loss, backward,
Adam, the field's per-step hook: density control's gradient statistics; its schedule is set so
no densification changes the count). Rounds interleave the backends in one process; the table
gives medians, the median per-round ratio with a bootstrap 95 % interval, and the compiled
render against the arithmetic floor (the issue's ~105 flops per composited (pixel, Gaussian)
pair and its per-pixel tests, 21 MFLOP for 98k pairs, at 33 GFLOP/s).

    python scripts/bench_splat.py                 # both cases, 1 and 2 threads
    python scripts/bench_splat.py --rounds 5 --threads 1
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from functools import partial

import numpy as np
import torch

from nvsbench.bench.cell.train import make_optimizer
from nvsbench.methods.camera import Camera
from nvsbench.methods.fields.gaussians import GaussianField
from nvsbench.methods.integrators.splat import Splat
from nvsbench.methods.integrators.splat_numba import warm_up
from nvsbench.scenes.cameras import look_at

# scene: (resolution, Gaussians, camera distance), lego_truck's and lego_city's rigs
CASES = {"lego_truck": (64, 10_000, 3.2), "lego_city": (100, 30_000, 3.6)}
FOV_DEG = 40.0
FLOOR_FLOPS_PER_PAIR = 21e6 / 98e3  # the 21 MFLOP for 98k composited pairs
FLOOR_FLOPS_PER_S = 33e9


def synthetic_field(n: int, resolution: int, distance: float, seed: int = 0) -> GaussianField:
    """``n`` Gaussians in ``[-0.8, 0.8]³``, about 0.5–3 px across at the camera distance."""
    torch.manual_seed(seed)
    f = GaussianField(n_init=8, sh_degree=3, densify_until=0.0, opacity_reset_every=1.0)
    g = torch.Generator().manual_seed(seed)
    px = 2 * distance * math.tan(math.radians(FOV_DEG) / 2) / resolution  # world size of 1 px
    with torch.no_grad():
        f.means = torch.nn.Parameter(1.6 * (torch.rand(n, 3, generator=g) - 0.5))
        f.log_scales = torch.nn.Parameter(
            torch.log(px * (0.3 + 1.2 * torch.rand(n, 3, generator=g)))
        )
        f.quats = torch.nn.Parameter(torch.randn(n, 4, generator=g))
        f.opacity_logits = torch.nn.Parameter(2.0 * torch.randn(n, generator=g))
        f.sh_dc = torch.nn.Parameter(torch.randn(n, 3, 1, generator=g))
        f.sh_rest = torch.nn.Parameter(0.1 * torch.randn(n, 3, 15, generator=g))
    f.active_sh_degree = 3
    f._reset_stats()
    return f


def rig_camera(resolution: int, distance: float) -> Camera:
    eye = distance * np.array([math.cos(0.5), math.sin(0.5), 0.6]) / math.hypot(1.0, 0.6)
    focal = 0.5 * resolution / math.tan(math.radians(FOV_DEG) / 2)
    return Camera(torch.tensor(look_at(eye), dtype=torch.float32), focal, resolution, resolution)


def render_step(field, splat, cam, targets):
    out = splat.render_image(field, cam, train=True)
    rgb_t, opa_t, dep_t = targets
    loss = (out.rgb - rgb_t).square().mean() + (out.opacity - opa_t).square().mean()
    loss = loss + 0.01 * (out.depth - dep_t).square().mean()
    loss.backward()
    field.zero_grad(set_to_none=True)
    field._observed = None
    return out.density_evals


def train_step(field, splat, cam, target, opt, step):
    out = splat.render_image(field, cam, train=True)
    pred = out.rgb + (1.0 - out.opacity[:, None])  # on white
    h = w = cam.width
    loss = field.image_loss(pred.reshape(h, w, 3), target)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    field.on_step(step, 10**9)  # gradient statistics; no densification at this schedule
    return out.density_evals


def timed(fn, reps: int) -> float:
    """Median seconds of ``reps`` calls after one untimed call (after the other backend ran,
    the first call pays for memory the allocator handed back meanwhile)."""
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bootstrap_ci(ratios: list[float], n: int = 2000, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    r = np.asarray(ratios)
    meds = np.median(rng.choice(r, (n, r.size)), axis=1)
    return float(np.quantile(meds, 0.025)), float(np.quantile(meds, 0.975))


def run_case(name: str, threads: int, rounds: int, reps: int) -> list[dict]:
    res, n, dist = CASES[name]
    torch.set_num_threads(threads)
    cam = rig_camera(res, dist)
    field = synthetic_field(n, res, dist)
    g = torch.Generator().manual_seed(1)
    targets = (
        torch.rand(res * res, 3, generator=g),
        torch.rand(res * res, generator=g),
        dist * torch.rand(res * res, generator=g),
    )
    target = torch.rand(res, res, 3, generator=g)
    splats = {b: Splat(tile=4, backend=b) for b in ("torch", "numba")}
    opts = {b: make_optimizer(field, 1e-4) for b in splats}
    clocks = {(k, b): [] for k in ("render", "step") for b in splats}
    pairs = render_step(field, splats["numba"], cam, targets)
    for r in range(rounds):
        for b, sp in splats.items():
            render = partial(render_step, field, sp, cam, targets)
            clocks["render", b].append(timed(render, reps))
            step = partial(train_step, field, sp, cam, target, opts[b], r)
            clocks["step", b].append(timed(step, reps))
    rows = []
    for kind in ("render", "step"):
        t, c = clocks[kind, "torch"], clocks[kind, "numba"]
        ratios = [a / b for a, b in zip(t, c, strict=True)]
        lo, hi = bootstrap_ci(ratios)
        floor = pairs * FLOOR_FLOPS_PER_PAIR / FLOOR_FLOPS_PER_S
        rows.append(
            {
                "case": f"{name} {res}² {n // 1000}k",
                "threads": threads,
                "clock": kind,
                "torch_ms": 1e3 * statistics.median(t),
                "numba_ms": 1e3 * statistics.median(c),
                "ratio": statistics.median(ratios),
                "ci": (lo, hi),
                "pairs": pairs,
                "x_floor": statistics.median(c) / floor if kind == "render" else float("nan"),
            }
        )
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds per case")
    ap.add_argument("--reps", type=int, default=3, help="steps per round (median taken)")
    args = ap.parse_args(argv)
    print(f"numba kernels compiled or loaded in {warm_up():.2f} s")
    rows = []
    for name in args.cases:
        for threads in args.threads:
            rows += run_case(name, threads, args.rounds, args.reps)
    print(
        "| case | threads | clock | torch ms | numba ms | torch / numba (95 % CI) | pairs "
        "| numba × floor |"
    )
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for r in rows:
        floor = "" if math.isnan(r["x_floor"]) else f"{r['x_floor']:.1f}"
        print(
            f"| {r['case']} | {r['threads']} | {r['clock']} | {r['torch_ms']:.1f} "
            f"| {r['numba_ms']:.2f} | {r['ratio']:.1f} ({r['ci'][0]:.1f}–{r['ci'][1]:.1f}) "
            f"| {r['pairs']:,} | {floor} |"
        )


if __name__ == "__main__":
    main()
