"""Anytime curves: checkpoints, a training clock without evaluation, untouched training RNG."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from nvsbench.bench.cell.data import rays_from_images
from nvsbench.bench.cell.evaluate import checkpoint_steps, curve_pixels, pixel_psnr
from nvsbench.bench.cell.train import train_field
from nvsbench.configs import CONFIG_DIR

STEPS = 8
# Far more than the whole tiny run takes: a clock that still shows it was not paused.
FAKE_EVAL_S = 1000.0


def test_checkpoints_are_geometric_and_end_at_the_last_step():
    c = checkpoint_steps(3000, 12)
    assert c[0] == 1 and c[-1] == 3000 and len(c) == 12
    assert all(a < b for a, b in zip(c, c[1:], strict=False))
    assert np.all(np.abs(np.array(c) - np.geomspace(1, 3000, 12)) <= 0.5)
    assert checkpoint_steps(15, 12)[-1] == 15 and len(checkpoint_steps(15, 12)) <= 12
    assert checkpoint_steps(150, 1) == [150]
    assert checkpoint_steps(150, 0) == []


@pytest.fixture(scope="module")
def one_thread():
    """Bitwise-reproducible training: with several threads, CPU scatter-adds in the backward
    pass may sum in a different order from run to run (a 1e-8 difference, seen here)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def tiny(lego_brick_32, one_thread):
    """Plenoxels (a field with stateful on_step: pruning, upsampling) + quadrature."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("bench", overrides=["field=plenoxels", "integrator=quadrature"])
    split = lego_brick_32.split("train")
    rays = rays_from_images(split.images, split.poses, split.focal, lego_brick_32.aabb)
    val = lego_brick_32.split("val")
    held_out = curve_pixels(
        rays_from_images(val.images, val.poses, val.focal, lego_brick_32.aabb), 256
    )

    def run(checkpoints=(), on_checkpoint_extra=None, **kw):
        torch.manual_seed(0)
        np.random.seed(0)
        field = instantiate(cfg.field.impl, aabb=np.asarray(lego_brick_32.aabb).tolist())
        integrator = instantiate(cfg.integrator.impl)

        def on_checkpoint(snapshot):
            if on_checkpoint_extra is not None:
                on_checkpoint_extra()
            return pixel_psnr(snapshot, integrator, held_out)

        tr = train_field(
            field,
            integrator,
            rays,
            steps=STEPS,
            batch_rays=256,
            lr=0.1,
            lr_final=0.01,
            checkpoints=checkpoints,
            on_checkpoint=on_checkpoint,
            **kw,
        )
        return tr, field

    return run


def test_curve_checkpoints_do_not_change_training_and_are_off_its_clock(tiny):
    plain, plain_field = tiny()
    assert plain.curve == []
    offset = [0.0]

    def slow_and_random():
        # an evaluation that draws random numbers and takes "1000 s" on the clock
        torch.rand(1000)
        np.random.rand(10)
        offset[0] += FAKE_EVAL_S

    planned = checkpoint_steps(STEPS, 4)
    curved, curved_field = tiny(
        checkpoints=planned,
        on_checkpoint_extra=slow_and_random,
        clock=lambda: time.perf_counter() + offset[0],
    )
    assert [step for step, _, _ in curved.curve] == planned
    times = [t for _, t, _ in curved.curve]
    assert all(a < b for a, b in zip(times, times[1:], strict=False))
    # evaluation excluded: the training clock never saw the 4 x 1000 s
    assert curved.train_s < FAKE_EVAL_S and times[-1] <= curved.train_s
    assert curved.checkpoint_s >= len(planned) * FAKE_EVAL_S
    # ... and it did not move the training: same losses, same parameters
    assert curved.losses == plain.losses
    for a, b in zip(plain_field.parameters(), curved_field.parameters(), strict=True):
        assert torch.equal(a, b)
    assert all(np.isfinite(v) and 5.0 < v < 60.0 for _, _, v in curved.curve)


def test_a_run_stopped_by_time_ends_its_curve_at_its_last_step(tiny):
    tr, _ = tiny(checkpoints=[STEPS], time_limit_s=0.0)
    assert tr.stopped_by_time and tr.steps_done == 1
    assert [step for step, _, _ in tr.curve] == [1]


class FakeProbe:
    """A reference workload that takes "1000 s" on the clock and reports fixed timings."""

    def __init__(self, offset):
        self.offset, self.calls = offset, 0

    def sample(self):
        self.calls += 1
        self.offset[0] += FAKE_EVAL_S
        return 0.004, 0.003


def test_reference_samples_are_off_the_clock_and_do_not_change_training(tiny):
    plain, plain_field = tiny()
    offset = [0.0]
    probe = FakeProbe(offset)
    planned = checkpoint_steps(STEPS, 4)
    tr, field = tiny(
        checkpoints=planned,
        clock=lambda: time.perf_counter() + offset[0],
        probe=probe,
        probe_interval_s=0.0,  # a sample after every step
    )
    assert tr.losses == plain.losses
    for a, b in zip(plain_field.parameters(), field.parameters(), strict=True):
        assert torch.equal(a, b)
    assert tr.train_s < FAKE_EVAL_S and tr.probe_s >= len(tr.reference) * FAKE_EVAL_S - 1
    assert probe.calls == len(tr.reference) + len(tr.calibration)
    # calibration before training; one per step, one per checkpoint and one at the end
    assert len(tr.calibration) == 5 and tr.calibration[0] == [0.004, 0.003]
    assert len(tr.reference) == STEPS + len(planned) + 1
    assert [s[0] for s in tr.reference] == sorted(s[0] for s in tr.reference)
    assert tr.reference[-1][0] == pytest.approx(tr.train_s)
    # every curve point has its clocks; CPU seconds grow and never exceed threads x wall
    assert len(tr.curve_clocks) == len(tr.curve) == len(planned)
    cpu = [c["cpu_s"] for c in tr.curve_clocks]
    assert all(a <= b for a, b in zip(cpu, cpu[1:], strict=False)) and 0 < cpu[-1] <= tr.cpu_s
    assert tr.cpu_s <= torch.get_num_threads() * tr.train_s + 0.05


def test_step_flops_counts_one_step_on_a_copy(tiny, lego_brick_32):
    from nvsbench.bench.cell.train import step_flops

    tr, field = tiny()
    split = lego_brick_32.split("train")
    rays = rays_from_images(split.images, split.poses, split.focal, lego_brick_32.aabb)
    before = [p.detach().clone() for p in field.parameters()]
    torch.manual_seed(3)
    want = torch.rand(2)
    torch.manual_seed(3)
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("bench", overrides=["field=nerf", "integrator=quadrature"])
    nerf = instantiate(cfg.field.impl, aabb=np.asarray(lego_brick_32.aabb).tolist())
    integ = instantiate(cfg.integrator.impl)
    torch.manual_seed(3)
    n1 = step_flops(nerf, integ, rays, batch_rays=64, lr=0.1, seed=0)
    n2 = step_flops(nerf, integ, rays, batch_rays=64, lr=0.1, seed=0)
    assert torch.equal(torch.rand(2), want)  # the RNG did not move
    assert n1 == n2 and n1 > 0  # an MLP: matmuls forward and backward
    # plenoxels has no matmul: the counter's count is 0, not a guess
    assert step_flops(field, tiny_integrator(), rays, batch_rays=64, lr=0.1, seed=0) == 0
    for a, b in zip(before, field.parameters(), strict=True):
        assert torch.equal(a, b)


def tiny_integrator():
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("bench", overrides=["integrator=quadrature"])
    return instantiate(cfg.integrator.impl)
