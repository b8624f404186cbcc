"""Safeguarded Newton for a monotone residual: the root of f(x) = 0 inside a bracket.

What: element-wise Newton steps, kept only inside the shrinking bracket ``(lo, hi)`` (and,
optionally, only where they at least halve the last step, as in Numerical Recipes' rtsafe),
bisection otherwise, until ``|f| ≤ tol`` everywhere or ``max_iters`` steps. Why: the exact
optical depths of the fields are inverted this way (the grid's quartic inside a segment, the
Fourier field's Λ along a ray); one loop serves both. Invariant: an element that has converged
never moves again, so dropping it from the iteration (``columns``) changes no value, and the
numpy route (the CPU, :func:`~methods.numerics.numpy_route.on_numpy`) does the same IEEE
operations as the tensor route, so the same bits.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor

from nvsbench.methods.numerics.numpy_route import on_numpy


@torch.no_grad()
def safeguarded_newton(
    residual: Callable,
    x: Tensor,
    lo: Tensor,
    hi: Tensor,
    tol: Tensor,
    *,
    max_iters: int,
    columns: tuple[Tensor, ...] | None = None,
    halve: bool = False,
) -> Tensor:
    """The ``x`` in ``[lo, hi]`` with ``f(x) = 0`` (no gradient), from the start ``x``.

    Args:
        residual: ``(x, *columns) -> (f, slope)``, ``f`` non-decreasing in ``x`` and
            ``slope = f' ≥ 0``. A Newton step needs ``slope > 0``.
        x, lo, hi, tol: the start, the bracket and the tolerance on ``|f|`` (one shape).
        max_iters: the most steps.
        columns: None: every element is iterated until all have converged (converged ones
            keep their ``x``; ``residual`` may be any tensor code). Else flat tensors the
            residual reads beside ``x`` (all flat): converged elements leave the iteration
            with their columns, and ``residual`` must be operator arithmetic, which on the
            CPU runs on numpy views of the same arrays.
        halve: take a Newton step only where it is at most half the previous step (rtsafe).

    A NaN residual (no finite optical depth gives one) leaves the bracket as it is. A slope
    in (0, tiny) gives a step beyond any bracket whenever ``|f| > tol``, so that case bisects
    however the division by the slope is guarded.
    """
    if columns is None:
        return _full_width(residual, x, lo, hi, tol, max_iters, halve)
    step_old = [hi - lo] if halve else []
    state = [s.detach().contiguous() for s in (x, lo, hi, tol, *step_old, *columns)]
    out = state[0].clone()
    live = torch.arange(out.shape[0], device=out.device)
    if on_numpy(out):
        into = out.numpy()  # a view: writes land in ``out``
        _compact(residual, into, [live.numpy(), *(s.numpy() for s in state)], max_iters, halve)
    else:
        _compact(residual, out, [live, *state], max_iters, halve)
    return out


def _step(f, slope, x, lo, hi, step_old, halve, xp):
    """One safeguarded step → (next x, lo, hi); ``f`` at ``x`` is not within tolerance."""
    lo = xp.where(f < 0, x, lo)
    hi = xp.where(f > 0, x, hi)
    step = f / xp.where(slope > 0, slope, xp.ones_like(slope))
    newton = x - step
    ok = (slope > 0) & (newton > lo) & (newton < hi)
    if halve:
        ok = ok & (2 * abs(step) <= step_old)
    return xp.where(ok, newton, 0.5 * (lo + hi)), lo, hi


def _full_width(residual, x, lo, hi, tol, max_iters, halve):
    step_old = hi - lo
    for _ in range(max_iters):
        f, slope = residual(x)
        done = abs(f) <= tol
        if bool(done.all()):
            break
        nxt, lo, hi = _step(f, slope, x, lo, hi, step_old, halve, torch)
        nxt = torch.where(done, x, nxt)
        if halve:
            step_old = abs(nxt - x)
        x = nxt
    return x


def _compact(residual, into, state, max_iters, halve) -> None:
    """The iteration on flat arrays ``state`` = (index into ``into``, x, lo, hi, tol, [last
    step when ``halve``], *columns), numpy arrays or tensors alike; each element's result is
    written into ``into`` at its index once it converges (or when the steps run out)."""
    xp = np if isinstance(into, np.ndarray) else torch
    live, x, lo, hi, tol, *cols = state
    step_old = cols.pop(0) if halve else None
    for _ in range(max_iters):
        f, slope = residual(x, *cols)
        done = abs(f) <= tol
        if bool(done.all()):
            break
        nxt, lo, hi = _step(f, slope, x, lo, hi, step_old, halve, xp)
        # the converged ones written out, the others kept (one index list, then gathers)
        fin, go = _where_true(done), _where_true(~done)
        _put(into, _take(live, fin), _take(x, fin))
        if halve:
            step_old = _take(abs(nxt - x), go)
        live, x, lo, hi, tol, *cols = (_take(s, go) for s in (live, nxt, lo, hi, tol, *cols))
    _put(into, live, x)


def _where_true(mask):
    """The indices of the True entries of a flat tensor or numpy array (the same kind)."""
    return mask.nonzero()[0] if isinstance(mask, np.ndarray) else mask.nonzero()[:, 0]


def _put(into, index, values) -> None:
    """``into[index] = values`` (a flat tensor by ``index_copy_``, or a numpy array)."""
    if isinstance(into, np.ndarray):
        into[index] = values
    else:
        into.index_copy_(0, index, values)


def _take(x, index):
    """``x[index]`` for a flat tensor (by ``index_select``, the fast gather) or numpy array."""
    return x[index] if isinstance(x, np.ndarray) else x.index_select(0, index)


__all__ = ["safeguarded_newton"]
