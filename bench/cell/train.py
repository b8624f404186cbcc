"""The training loop. The harness owns it: fields only compute, and step through their hooks.

One loop for every field × integrator: random ray batches from the training images (seeded),
photometric MSE on white-composited colour (plus any auxiliary predictions the integrator
returns, plus the field's regulariser), Adam with per-group learning rates decayed
exponentially, the field's ``on_step`` hook after every step, and a NaN guard that ends the run
with the step and the loss.

An integrator that draws whole images (``renders_images``, e.g. ``splat``) trains on whole
images instead: each step draws one training view (seeded), renders it from its camera and
takes the field's ``image_loss`` of the white-composited image (the loss curve stays its MSE).
When ``on_step`` replaces parameters the optimiser is rebuilt; a field that says how its new
parameters continue the old ones (``optimizer_carry``) keeps their Adam state.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from nvsbench.bench.cell.compile import compile_for_training
from nvsbench.bench.cell.data import RayBatch, composite_render
from nvsbench.bench.stats.cost import CALIBRATION_SAMPLES, PROBE_INTERVAL_S, load_average

# Adam's epsilon: the PyTorch default is 1e-8; hash tables and grids with tiny gradients train
# better with a smaller one (Instant-NGP uses 1e-15). Fields can override per group.
ADAM_EPS = 1e-15
ADAM_BETAS = (0.9, 0.99)


class TrainingDiverged(RuntimeError):
    """The loss became NaN / inf; carries the step and the last loss value."""

    def __init__(self, step: int, loss: float):
        super().__init__(f"training diverged at step {step}: loss = {loss}")
        self.step = step
        self.loss = loss


@dataclass
class TrainResult:
    losses: list[float] = field(default_factory=list)  # per step, photometric MSE (main render)
    steps_done: int = 0
    train_s: float = 0.0
    rays_per_s: float = 0.0
    density_evals_per_ray: float = 0.0
    color_evals_per_ray: float = 0.0
    stopped_by_time: bool = False
    # torch.compile (cell.compile) and an integrator's kernels (prepare) before the clock starts
    compile_s: float = 0.0
    # (step, train_s, value) at each checkpoint; train_s excludes all checkpoint time
    curve: list[tuple[int, float, float]] = field(default_factory=list)
    checkpoint_s: float = 0.0  # wall seconds spent in checkpoint evaluation (not in train_s)
    # process CPU seconds of training (all threads; checkpoints and reference samples excluded)
    cpu_s: float = 0.0
    # per curve point: {"cpu_s": CPU seconds so far, "load": 1-min load average or None}
    curve_clocks: list[dict] = field(default_factory=list)
    # the interleaved reference workload (bench.stats.cost): [train_s, wall_s, cpu_s, train_cpu_s]
    # per sample (its position on the training wall and CPU clocks, its own wall and CPU seconds),
    # and [wall_s, cpu_s] per calibration sample before training; both empty without a probe
    reference: list[list[float]] = field(default_factory=list)
    calibration: list[list[float]] = field(default_factory=list)
    probe_s: float = 0.0  # wall seconds spent sampling the reference (not in train_s)
    load_start: float | None = None  # 1-min load average when training started / ended
    load_end: float | None = None
    rays_per_step: int = 0  # batch_rays, or a whole view's pixels for image training

    @property
    def final_psnr(self) -> float:
        """Training PSNR from the mean MSE of the last 10 % of steps (≥ 1 step)."""
        if not self.losses:
            return float("nan")
        k = max(1, len(self.losses) // 10)
        mse = sum(self.losses[-k:]) / k
        return -10.0 * math.log10(max(mse, 1e-12))


def make_optimizer(field_module, lr: float) -> torch.optim.Optimizer:
    groups = field_module.param_groups(lr)
    for g in groups:
        g.setdefault("base_lr", g["lr"])
    return torch.optim.Adam(groups, lr=lr, betas=ADAM_BETAS, eps=ADAM_EPS)


def set_decayed_lr(opt: torch.optim.Optimizer, lr: float, lr_final: float | None, frac: float):
    """Exponential decay from each group's base lr to base * (lr_final / lr) at ``frac = 1``;
    a group with its own ``lr_final_ratio`` decays to base * that ratio instead."""
    frac = min(max(frac, 0.0), 1.0)
    ratio = None if lr_final is None else lr_final / lr
    for g in opt.param_groups:
        r = g.get("lr_final_ratio", ratio)
        g["lr"] = g["base_lr"] * (1.0 if r is None else r**frac)


def carry_optimizer_state(old: torch.optim.Optimizer, new: torch.optim.Optimizer, carry) -> None:
    """Adam state from ``old`` into the rebuilt ``new``: unchanged parameters keep theirs; for
    each ``(old_param, new_param, src)`` of ``carry`` (``Field.optimizer_carry``), new row ``i``
    takes old row ``src[i]``'s moments (zeros where ``src[i] < 0``) and the old step count."""
    remap = {id(n): (o, src) for o, n, src in carry}
    for group in new.param_groups:
        for p in group["params"]:
            if id(p) not in remap:
                if p in old.state:
                    new.state[p] = old.state[p]
                continue
            o, src = remap[id(p)]
            st = old.state.get(o)
            if not st:
                continue
            state = {"step": st["step"].clone() if torch.is_tensor(st["step"]) else st["step"]}
            ok = src >= 0
            for key in ("exp_avg", "exp_avg_sq"):
                v = torch.zeros_like(p)
                v[ok] = st[key][src[ok]]
                state[key] = v
            new.state[p] = state


def rebuild_optimizer(field_module, old: torch.optim.Optimizer, lr: float):
    """A new optimiser after ``on_step`` replaced parameters; Adam state carried over where the
    field says how (``optimizer_carry``), none otherwise."""
    opt = make_optimizer(field_module, lr)
    carry = getattr(field_module, "optimizer_carry", None)
    if carry is not None:
        carry_optimizer_state(old, opt, carry())
    return opt


def step_loss(
    field_module, out, rgb: Tensor, image_hw: tuple[int, int] | None = None
) -> tuple[Tensor, Tensor]:
    """The training objective of one batch and its photometric part, the MSE of the
    white-composited render against ``rgb``: that MSE plus the same for each auxiliary prediction
    of the integrator (NeRF's coarse pass) or, for one whole rendered image (``image_hw`` =
    ``(H, W)``, ``rgb`` ``[H * W, 3]``), the field's ``image_loss`` of the ``[H, W, 3]`` render;
    plus the field's regularizer → ``(loss, photometric mse)``."""
    pred = composite_render(out.rgb, out.opacity)
    mse = torch.mean((pred - rgb) ** 2)
    if image_hw is None:
        loss = mse
        for aux, aux_opacity in zip(out.aux_rgb, out.aux_opacity, strict=True):
            loss = loss + torch.mean((composite_render(aux, aux_opacity) - rgb) ** 2)
    else:
        h, w = image_hw
        loss = field_module.image_loss(pred.reshape(h, w, 3), rgb.reshape(h, w, 3))
    reg = field_module.regularizer()
    if reg is not None:
        loss = loss + reg
    return loss, mse


@contextmanager
def frozen_rng(device: torch.device):
    """Run a block without moving any random state the training run draws from (torch on the
    CPU and ``device``, numpy): evaluation between steps must not change the steps after it."""
    devices = [device] if device.type == "cuda" else []
    np_state = np.random.get_state()
    with torch.random.fork_rng(devices=devices):
        yield
    np.random.set_state(np_state)


def trains_on_images(integrator) -> bool:
    """Whether ``integrator`` draws whole images (and so trains on them)."""
    return bool(getattr(integrator, "renders_images", False))


def batch_loss(field_module, integrator, data: RayBatch, batch_rays: int, gen, device):
    """One training batch: ``batch_rays`` rays drawn with ``gen``, rendered in training mode,
    and their loss → ``(loss, photometric mse, RenderOut)``; for an integrator that draws
    whole images, one training view drawn with ``gen`` instead (``batch_rays`` unused). The
    training loop and :func:`step_flops` share it, so the step they count is the step that
    trains."""
    if trains_on_images(integrator):
        n_img, h, w = data.image_shape
        k = int(torch.randint(n_img, (1,), generator=gen))
        out = integrator.render_image(field_module, data.camera(k), train=True, generator=gen)
        loss, mse = step_loss(field_module, out, data.image(k).rgb, (h, w))
        return loss, mse, out
    idx = torch.randint(len(data), (batch_rays,), generator=gen).to(device)
    batch = data.index(idx)
    out = integrator.render(
        field_module, batch.rays, batch.near, batch.far, train=True, generator=gen
    )
    loss, mse = step_loss(field_module, out, batch.rgb)
    return loss, mse, out


def train_field(
    field_module,
    integrator,
    data: RayBatch,
    *,
    steps: int,
    batch_rays: int,
    lr: float,
    lr_final: float | None = None,
    seed: int = 0,
    device: str | torch.device = "cpu",
    time_limit_s: float | None = None,
    progress: bool = False,
    log_every: int = 50,
    compile: bool = False,
    checkpoints: Sequence[int] = (),
    on_checkpoint: Callable[[object], float] | None = None,
    clock: Callable[[], float] = time.perf_counter,
    probe=None,
    probe_interval_s: float = PROBE_INTERVAL_S,
) -> TrainResult:
    """Train ``field_module`` with ``integrator`` on the rays of ``data``.

    Only rays that hit the scene box are sampled: the others are background by construction
    and would cost field evaluations for nothing. An integrator that draws whole images
    trains on whole training views instead (module docstring; ``batch_rays`` unused, the
    record's rays per step are the view's pixels).

    Args:
        steps: optimiser steps (the budget; schedules inside fields are fractions of it).
        batch_rays: rays per step.
        lr, lr_final: learning rate at the start and (exponentially decayed) at the end.
        seed: seeds the batch order and the integrator's jitter.
        time_limit_s: stop early once training wall time exceeds it (``stopped_by_time``).
        compile: torch.compile the field first (:mod:`nvsbench.bench.cell.compile`), timed apart.
        checkpoints: step counts after which ``on_checkpoint(copy_of_field)`` is called and its
            value put on ``result.curve``; the last step done is always one (also when stopped
            by time). Its time is taken off the training clock, and it runs on a copy of the
            field with the RNG states saved and restored, so a run with checkpoints trains
            exactly as one without.
        clock: the wall clock (seconds).
        probe: a :class:`~nvsbench.bench.stats.cost.ReferenceProbe`, sampled before training
            (calibration), every ``probe_interval_s`` training seconds, at each checkpoint and
            at the end, off the training clock (``result.reference``); None: no samples.

    Raises:
        TrainingDiverged: the loss became non-finite (step and loss recorded).
    """
    if steps < 1 or batch_rays < 1:
        raise ValueError(f"steps and batch_rays must be >= 1, got {steps}, {batch_rays}")
    device = torch.device(device)
    hit = (data.far > data.near).nonzero(as_tuple=True)[0]
    if hit.numel() == 0:
        raise ValueError("no training ray hits the scene box: check the dataset's aabb and poses")
    images = trains_on_images(integrator)
    data = data.to(device) if images else data.index(hit).to(device)
    rays_per_step = data.image_shape[1] * data.image_shape[2] if images else batch_rays
    if images and compile:
        raise ValueError(
            f"compile=true compiles a field for ray batches; {integrator.name!r} trains on "
            "whole images: run it with compile=false"
        )
    field_module.to(device).train()
    compile_s = compile_for_training(
        field_module,
        integrator,
        data,
        batch_rays=batch_rays,
        device=device,
        loss_fn=step_loss,
        enabled=compile,
    )
    # an integrator's compiled kernels (splat's numba backend): compiled or loaded now, timed
    # with compile_s, not train_s
    compile_s += integrator.prepare()
    gen = torch.Generator().manual_seed(seed)
    opt = make_optimizer(field_module, lr)
    result = TrainResult(compile_s=compile_s, rays_per_step=rays_per_step)
    dens = col = 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, desc="train", dynamic_ncols=True, mininterval=1.0)
    checkpoints = set(checkpoints) if on_checkpoint is not None else set()
    paused = 0.0  # checkpoint and probe seconds, off the training clock
    paused_cpu = 0.0  # their process CPU seconds, off the CPU clock
    last_probe = -math.inf  # training seconds at the last reference sample

    def sample_reference(train_s: float, train_cpu_s: float) -> None:
        nonlocal paused, paused_cpu, last_probe
        t0, c0 = clock(), time.process_time()
        wall, cpu = probe.sample()
        result.reference.append([train_s, wall, cpu, train_cpu_s])
        last_probe = train_s
        dt = clock() - t0
        paused += dt
        paused_cpu += time.process_time() - c0
        result.probe_s += dt

    def checkpoint(done: int) -> None:
        nonlocal paused, paused_cpu
        t0, c0 = clock(), time.process_time()
        train_s = t0 - t_start - paused
        cpu_s = c0 - c_start - paused_cpu
        load = load_average()
        if probe is not None:
            sample_reference(train_s, cpu_s)
        t1, c1 = clock(), time.process_time()
        with frozen_rng(device):
            # On a copy: evaluation may build caches or change a field's mode, and even a
            # float-level change in what training later reads would move the final numbers.
            value = on_checkpoint(copy.deepcopy(field_module))
        dt = clock() - t1
        paused += dt
        paused_cpu += time.process_time() - c1
        result.checkpoint_s += dt
        result.curve.append((done, train_s, float(value)))
        result.curve_clocks.append({"cpu_s": cpu_s, "load": load})

    if probe is not None:
        for _ in range(CALIBRATION_SAMPLES):
            result.calibration.append(list(probe.sample()))
    result.load_start = load_average()
    t_start, c_start = clock(), time.process_time()
    for step in range(steps):
        loss, mse, out = batch_loss(field_module, integrator, data, batch_rays, gen, device)
        value = float(loss.detach())
        if not math.isfinite(value):
            raise TrainingDiverged(step, value)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        set_decayed_lr(opt, lr, lr_final, (step + 1) / steps)
        if field_module.on_step(step, steps):
            opt = rebuild_optimizer(field_module, opt, lr)
            set_decayed_lr(opt, lr, lr_final, (step + 1) / steps)
        result.losses.append(float(mse.detach()))
        dens += out.density_evals
        col += out.color_evals
        result.steps_done = step + 1
        if step + 1 in checkpoints:
            checkpoint(step + 1)
        elapsed = clock() - t_start - paused
        if probe is not None and elapsed - last_probe >= probe_interval_s:
            sample_reference(elapsed, time.process_time() - c_start - paused_cpu)
        if bar is not None and (step % log_every == 0 or step == steps - 1):
            bar.set_postfix(
                loss=f"{result.losses[-1]:.4f}",
                psnr=f"{-10 * math.log10(max(result.losses[-1], 1e-12)):.2f}",
                rays_s=f"{(step + 1) * rays_per_step / max(elapsed, 1e-9):.0f}",
            )
            bar.update(step + 1 - bar.n)
        if time_limit_s is not None and elapsed > time_limit_s:
            result.stopped_by_time = True
            if checkpoints and step + 1 not in checkpoints:
                checkpoint(step + 1)
            break
    result.train_s = clock() - t_start - paused
    result.cpu_s = time.process_time() - c_start - paused_cpu
    result.load_end = load_average()
    if probe is not None:
        sample_reference(result.train_s, result.cpu_s)  # the last stretch has its own sample
    if bar is not None:
        bar.close()
    n_rays = result.steps_done * rays_per_step
    result.rays_per_s = n_rays / max(result.train_s, 1e-9)
    result.density_evals_per_ray = dens / n_rays
    result.color_evals_per_ray = col / n_rays
    field_module.eval()
    return result


def step_flops(field_module, integrator, data: RayBatch, *, batch_rays: int, lr: float, seed: int):
    """FLOPs of one training step (forward, backward, optimiser) of ``field_module`` as it is
    now, counted by ``torch.utils.flop_counter.FlopCounterMode`` (matmul-like ops) on a copy
    with the RNG states saved and restored: a deterministic cost beside the evaluation counts.
    None when the counter cannot run the step (e.g. a compiled field)."""
    from torch.utils.flop_counter import FlopCounterMode

    device = next(iter(field_module.parameters()), torch.empty(0)).device
    hit = (data.far > data.near).nonzero(as_tuple=True)[0]
    data = data.to(device) if trains_on_images(integrator) else data.index(hit).to(device)
    with frozen_rng(device):
        model = copy.deepcopy(field_module).train()
        opt = make_optimizer(model, lr)
        gen = torch.Generator().manual_seed(seed)
        try:
            with FlopCounterMode(display=False) as counter:
                loss, _, _ = batch_loss(model, integrator, data, batch_rays, gen, device)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
        except Exception:  # the counter is a bonus figure: never a reason for a cell to fail
            return None
    return int(counter.get_total_flops())
