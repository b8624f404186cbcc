"""The compiled training step (bench.cell.compile, inductor C++) gives eager's loss and
gradients."""

from __future__ import annotations

import pytest
import torch

from nvsbench.bench.cell.compile import compile_for_training
from nvsbench.bench.cell.data import RayBatch
from nvsbench.bench.cell.train import step_loss
from nvsbench.methods.fields.nerf import NeRF
from nvsbench.methods.integrators.quadrature import Quadrature
from nvsbench.methods.rays import Rays
from nvsbench.scenes.camera_rays import ray_aabb

AABB = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]
N_RAYS = 64
# Fusion reorders float32 sums: loss and gradients agree to this (relative to their scale).
COMPILE_RTOL = 1e-5

pytestmark = pytest.mark.slow  # inductor compiles C++ with gcc: tens of seconds on 2 cores


def _batch(n=N_RAYS, seed=0) -> RayBatch:
    g = torch.Generator().manual_seed(seed)
    o = 3.0 * torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    d = torch.nn.functional.normalize(-o + 0.3 * torch.randn(n, 3, generator=g), dim=-1)
    near, far, _ = ray_aabb(o, d, torch.tensor(AABB))
    rgb = torch.rand(n, 3, generator=g)
    return RayBatch(Rays(o, d), near, far, rgb, torch.zeros(n), (1, 1, n))


def _loss_and_grads(field, integrator, batch):
    out = integrator.render(
        field,
        batch.rays,
        batch.near,
        batch.far,
        train=True,
        generator=torch.Generator().manual_seed(1),
    )
    loss, _ = step_loss(field, out, batch.rgb)
    field.zero_grad(set_to_none=True)
    loss.backward()
    grads = [p.grad.detach().clone() for p in field.parameters()]
    field.zero_grad(set_to_none=True)
    return loss.detach(), grads


def test_compiled_step_matches_eager():
    torch.manual_seed(0)
    field = NeRF(
        AABB, n_layers=3, width=32, skips=(1,), pos_frequencies=4, dir_frequencies=2, color_width=16
    )
    integrator = Quadrature(n_samples=16)
    batch = _batch()
    loss_e, grads_e = _loss_and_grads(field, integrator, batch)
    before = [p.detach().clone() for p in field.parameters()]
    seconds = compile_for_training(
        field,
        integrator,
        _batch(seed=3),
        batch_rays=N_RAYS,
        device="cpu",
        loss_fn=step_loss,
        enabled=True,
    )
    assert seconds > 0
    # Compiling ran a step but changed no parameter and left no gradient behind.
    assert all(torch.equal(p, q) for p, q in zip(field.parameters(), before, strict=True))
    assert all(p.grad is None for p in field.parameters())
    loss_c, grads_c = _loss_and_grads(field, integrator, batch)
    torch.testing.assert_close(loss_c, loss_e, rtol=COMPILE_RTOL, atol=0)
    for gc, ge in zip(grads_c, grads_e, strict=True):
        torch.testing.assert_close(
            gc, ge, rtol=COMPILE_RTOL, atol=COMPILE_RTOL * ge.abs().max().item()
        )


def test_disabled_is_a_no_op():
    field = NeRF(
        AABB, n_layers=2, width=16, skips=(), pos_frequencies=2, dir_frequencies=2, color_width=8
    )
    call = field.density
    assert (
        compile_for_training(
            field,
            Quadrature(n_samples=4),
            _batch(8),
            batch_rays=8,
            device="cpu",
            loss_fn=step_loss,
            enabled=False,
        )
        == 0.0
    )
    assert field.density == call
