"""How a cell's worker threads wait: OpenMP's wait policy, set before torch is imported.

torch's CPU kernels run on an OpenMP pool (GNU libgomp in the pip builds, MKL's BLAS on the same
runtime). By default a worker that reaches a barrier spins for a while before it sleeps. On an
idle machine that saves a wake-up; beside another process it burns the core the other process
needs, and the cell pays twice: its wall time grows and its CPU seconds count the spinning
(measured: a 2-thread quick cell next to one CPU-bound process, 87 CPU s with the default
policy, 44 with ``PASSIVE``, the same PSNR to the bit; docs/design.md §10). ``PASSIVE`` makes
waiting workers sleep, so a cell's CPU seconds are its work at any thread count and the cost
model can read them (:func:`nvsbench.bench.cost.unit_clock`).

The OpenMP runtime reads the variable once, when torch loads it, so this runs from
``nvsbench/bench/__init__.py``, before any module of the package imports torch. A value already
in the environment wins (``OMP_WAIT_POLICY=ACTIVE nvs-bench ...`` restores spinning). This module
imports nothing heavy.
"""

from __future__ import annotations

import os
import sys

WAIT_ENV = "OMP_WAIT_POLICY"
DEFAULT_WAIT_POLICY = "PASSIVE"
# Where the policy in effect came from (recorded in each record's machine block).
SOURCE_HARNESS, SOURCE_ENV, SOURCE_LATE = "nvsbench", "environment", "torch imported first"

_source: str | None = None


def yield_when_waiting() -> None:
    """Set ``OMP_WAIT_POLICY=PASSIVE`` unless the environment sets it or torch is already loaded
    (then it is too late to matter, and :func:`wait_policy` says so)."""
    global _source
    if _source is not None:
        return
    if WAIT_ENV in os.environ:
        _source = SOURCE_ENV
    elif "torch" in sys.modules:
        _source = SOURCE_LATE
    else:
        os.environ[WAIT_ENV] = DEFAULT_WAIT_POLICY
        _source = SOURCE_HARNESS


def wait_policy() -> dict:
    """The wait policy this process's OpenMP runtime started with and where it came from:
    ``{"omp_wait_policy": "PASSIVE" | "ACTIVE" | "default", "wait_policy_source": ...}``."""
    value = os.environ.get(WAIT_ENV) if _source != SOURCE_LATE else None
    return {
        "omp_wait_policy": value.upper() if value else "default",
        "wait_policy_source": _source or SOURCE_LATE,
    }


def waits_passively() -> bool:
    """Whether idle workers of this process sleep instead of spinning (so CPU time is work)."""
    return wait_policy()["omp_wait_policy"] == "PASSIVE"
