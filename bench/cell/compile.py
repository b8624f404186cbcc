"""Optional ``torch.compile`` of a field for the training loop (inductor's CPU C++ backend).

``compile=true`` (a bench config key, default false) compiles the field's ``__call__`` and
``density`` with inductor, which fuses the elementwise work around the matmuls (activations,
their backward masks, bias adds, copies) into generated C++ loops; gcc builds them, nothing is
downloaded. Compilation happens in :func:`compile_for_training`, before the loop's clock starts,
on one batch that is not part of training (its gradients are dropped), so the record shows
``compile_s`` apart from ``train_s``. Compiled kernels round differently from eager ones
(fusion reorders sums), so a compiled cell is a different cell: its config hash includes
``compile`` while an eager cell's hash is what it was before the key existed.

Why the default is eager: see ``reports/perf.md`` (the measured gain and compile time on this
machine's CPUs decide it).
"""

from __future__ import annotations

import time

import torch

# Shapes that vary from step to step (the opacity-inversion integrators evaluate colour only on
# active rays) would recompile a static graph per shape; "None" lets dynamo mark a dimension
# dynamic once it has seen it change (one extra compile), which keeps the static-shape case
# (quadrature: rays × samples every step) at its fastest kernels.
COMPILE_DYNAMIC = None
# Seed of the compile batch's ray choice and jitter: independent of the training stream, which
# the compile step must not advance.
COMPILE_BATCH_SEED = 12345


def compile_field(field_module) -> None:
    """Compile ``field_module``'s ``__call__`` (forward) and ``density`` in place (lazily: the
    first call of each compiles)."""
    field_module.compile(dynamic=COMPILE_DYNAMIC)
    density = field_module.density
    field_module.density = torch.compile(density, dynamic=COMPILE_DYNAMIC)


def compile_for_training(
    field_module, integrator, data, *, batch_rays: int, device, loss_fn, enabled: bool
) -> float:
    """Compile the field and run one training-shaped step so compilation happens now.

    Args:
        data: the training rays (already on ``device``, box-hitting only).
        loss_fn: ``(field, render_out, rgb) -> (loss, mse)``, the loop's objective.
        enabled: False does nothing (the eager fallback) and returns 0.

    Returns:
        Seconds spent compiling (the compile batch's forward and backward included); the
        field's gradients are cleared afterwards and no optimiser state exists yet, so the
        training that follows starts from the same parameters as an eager run.
    """
    if not enabled:
        return 0.0
    t0 = time.perf_counter()
    compile_field(field_module)
    gen = torch.Generator().manual_seed(COMPILE_BATCH_SEED)
    idx = torch.randint(len(data), (batch_rays,), generator=gen).to(device)
    batch = data.index(idx)
    out = integrator.render(
        field_module, batch.rays, batch.near, batch.far, train=True, generator=gen
    )
    loss, _ = loss_fn(field_module, out, batch.rgb)
    loss.backward()
    field_module.zero_grad(set_to_none=True)
    return time.perf_counter() - t0


__all__ = ["COMPILE_BATCH_SEED", "COMPILE_DYNAMIC", "compile_field", "compile_for_training"]
