"""The runner's named steps: which one is in progress, their wall seconds, and the one failure
wrapper that records a failing step as the cell's failure so that the sweep goes on."""

from __future__ import annotations

import sys
import time
import traceback
from contextlib import contextmanager

from nvsbench.bench.cell.train import TrainingDiverged
from nvsbench.bench.records import results as R
from nvsbench.bench.records.sweep import first_line


class Steps:
    """Runs the runner's named steps and remembers which one is in progress, so that a failure
    is recorded with the step that raised (``failed_phase``)."""

    def __init__(self):
        self.phase = "setup"

    def __call__(self, phase: str, fn, *args):
        self.phase = phase
        return fn(*args)


def timed(timing: R.Timing, key: str, fn):
    """``fn`` wrapped so that its wall seconds land in ``timing[key]`` when it returns."""

    def call(*args):
        t0 = time.perf_counter()
        value = fn(*args)
        timing[key] = time.perf_counter() - t0
        return value

    return call


@contextmanager
def failure_wrapper(rec: R.Record):
    """The one failure wrapper around a cell's steps: an exception in any step is recorded as
    the cell's failure (type, message, step, traceback) and reported in one line; the sweep goes
    on. Yields the :class:`Steps` runner."""
    steps = Steps()
    try:
        yield steps
        rec["status"] = R.STATUS_OK
    except Exception as e:  # one failing cell must not stop the sweep
        rec["status"] = R.STATUS_FAILED
        rec["error"] = f"{type(e).__name__}: {e}"
        rec["failed_phase"] = steps.phase
        rec["traceback"] = traceback.format_exc()
        if isinstance(e, TrainingDiverged):
            rec["failed_step"], rec["failed_loss"] = e.step, e.loss
        print(
            f"[nvs-bench] FAILED {rec['cell']} in {steps.phase}: {first_line(rec['error'])}\n"
            f"[nvs-bench]   traceback in {rec['cell']}/{R.RECORD_NAME}",
            file=sys.stderr,
        )
