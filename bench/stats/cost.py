"""The cost model: training seconds expressed in a machine-normalised unit.

A wall-clock second depends on what else the machine was doing. A small fixed *reference
workload* (a matmul and a gather / scatter on fixed inputs, a few ms) is timed interleaved with
training, off the training clock; a stretch of training that took ``dt`` seconds while the
reference took ``r`` seconds costs ``dt / r`` *reference units*. Load that slows the step and the
reference alike cancels in the ratio; a slower step does not. The clock both are read on is the
cell's *unit clock*: process CPU time (time-slicing with other processes stretches wall time, not
CPU time, and what slows the CPU itself slows both) at one torch thread, and at more when idle
OpenMP workers sleep (``OMP_WAIT_POLICY=PASSIVE``, :mod:`nvsbench.bench.cell.threads`); wall
time at more threads under the default policy, where workers spinning at barriers count as CPU
time.
*Idle seconds* = reference units × the reference's time on an idle machine, a figure in seconds
comparable across cells and loads (docs/design.md §10).

Everything below :class:`ReferenceProbe` is a pure function on timings, so a record's raw
reference samples are enough to recompute (or re-model) its costs.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np
import torch

# The reference workload's identity: records with another name are not in the same unit.
REFERENCE_NAME = "matmul256x2+gather32k-v1"
MATMUL_N, MATMUL_REPEATS = 256, 2
GATHER_ROWS, GATHER_WIDTH, GATHER_INDICES = 16384, 16, 32768
REFERENCE_SEED = 0
# Reference samples taken before training starts: the cell's idle-ish calibration.
CALIBRATION_SAMPLES = 5
# Training seconds between interleaved reference samples: often enough to follow a load that
# changes over seconds, rare enough that the probe costs about 1 % of training.
PROBE_INTERVAL_S = 0.5
# Reference samples on each side of a sample in the rolling median that sets the local unit:
# a window of 5 samples (about 2.5 s of training) damps one sample hit by a scheduler slice.
HALF_WINDOW = 2
# The unit clocks (see the module docstring): CPU time at one thread, wall time at more.
CLOCK_CPU, CLOCK_WALL = "cpu", "wall"


class ReferenceProbe:
    """The fixed reference workload on ``device``, at the current torch thread count.

    ``sample()`` runs it once and returns its ``(wall_s, cpu_s)`` (process CPU seconds, all
    threads). Inputs are drawn once from a private generator, so the global RNG never moves.
    """

    name = REFERENCE_NAME

    def __init__(self, device: str | torch.device = "cpu"):
        self.device = torch.device(device)
        gen = torch.Generator().manual_seed(REFERENCE_SEED)
        self.a = torch.randn(MATMUL_N, MATMUL_N, generator=gen).to(self.device)
        self.table = torch.randn(GATHER_ROWS, GATHER_WIDTH, generator=gen).to(self.device)
        self.index = torch.randint(GATHER_ROWS, (GATHER_INDICES,), generator=gen).to(self.device)
        self.threads = torch.get_num_threads()
        self.sample()  # warm-up: first-call allocations are not the machine's speed

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def _work(self) -> float:
        x = self.a
        for _ in range(MATMUL_REPEATS):
            x = torch.tanh(x @ self.a)
        rows = self.table.index_select(0, self.index)
        acc = torch.zeros_like(self.table).index_add_(0, self.index, rows)
        return float(x[0, 0] + acc[0, 0])

    def sample(self) -> tuple[float, float]:
        self._sync()
        w0, c0 = time.perf_counter(), time.process_time()
        with torch.no_grad():
            self._work()
        self._sync()
        return time.perf_counter() - w0, time.process_time() - c0


def reference_timing(device: str | torch.device = "cpu", n: int = 60) -> dict:
    """The reference workload timed ``n`` times in a row at the current thread count: median
    and 10th / 90th percentile wall ms, median CPU ms, and the load average. On an idle machine
    the median wall ms is the idle constant of ``budget.idle_reference_ms``."""
    probe = ReferenceProbe(device)
    s = np.asarray([probe.sample() for _ in range(n)]) * 1000
    p10, p90 = np.percentile(s[:, 0], [10, 90])
    return {
        "device": str(probe.device),
        "threads": probe.threads,
        "samples": n,
        "wall_ms": float(np.median(s[:, 0])),
        "wall_p10_ms": float(p10),
        "wall_p90_ms": float(p90),
        "cpu_ms": float(np.median(s[:, 1])),
        "load": load_average(),
    }


def thread_scaling(at: int, threads: int, device: str | torch.device = "cpu", n: int = 15) -> float:
    """The reference's CPU seconds at ``threads`` torch threads over its CPU seconds at ``at``,
    medians of ``n`` samples each, taken alternately in this process (the thread count restored
    after). With sleeping workers CPU time is work, which time-slicing does not stretch, so the
    ratio holds on a busy machine; it carries a constant measured at ``at`` threads on an idle
    machine to ``threads`` (:func:`nvsbench.bench.cell.budget.idle_reference_seconds`)."""
    before = torch.get_num_threads()
    cpu = {at: [], threads: []}
    try:
        probes = {}
        for k in cpu:
            torch.set_num_threads(k)
            probes[k] = ReferenceProbe(device)
        for _ in range(n):
            for k, probe in probes.items():
                torch.set_num_threads(k)
                cpu[k].append(probe.sample()[1])
    finally:
        torch.set_num_threads(before)
    return float(np.median(cpu[threads]) / np.median(cpu[at]))


def load_average() -> float | None:
    """The 1-minute load average (None where the OS has none)."""
    try:
        return float(os.getloadavg()[0])
    except (OSError, AttributeError):
        return None


# --- Pure functions on timings ---


def _windows(m: int, half_window: int) -> tuple[np.ndarray, np.ndarray]:
    """``[m, 2h+1]`` indices of each sample's window (clipped at the ends: ``[m]`` counts of
    valid entries, the valid ones first)."""
    lo = np.maximum(np.arange(m) - half_window, 0)
    hi = np.minimum(np.arange(m) + half_window, m - 1)
    count = hi - lo + 1
    idx = lo[:, None] + np.arange(2 * half_window + 1)[None, :]
    return np.minimum(idx, m - 1), count


def _window_median(values: np.ndarray, idx: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Median over the first ``count`` entries of each row of ``values[..., idx]``."""
    v = values[..., idx]
    valid = np.arange(idx.shape[1])[None, :] < count[:, None]
    return np.nanmedian(np.where(valid, v, np.nan), axis=-1)


def local_reference(samples_r, half_window: int = HALF_WINDOW) -> np.ndarray:
    """Rolling median of reference seconds ``[m]`` over ``2·half_window + 1`` neighbouring
    samples (the window shrinks at the ends): the reference's time under the load around each
    sample. Example: ``[1, 1, 9, 1, 1]`` → all 1 (one outlier in five is ignored)."""
    r = np.asarray(samples_r, dtype=float)
    if r.ndim != 1 or r.size == 0 or not np.all(r > 0):
        raise ValueError(f"reference samples must be a non-empty [m] of seconds > 0, got {r!r}")
    idx, count = _windows(r.size, half_window)
    return _window_median(r, idx, count)


def unit_clock(samples: list[list[float]], threads: int, passive: bool = False) -> str:
    """The clock a run's reference units are read on: CPU time at one torch thread, or at any
    thread count when idle workers sleep (``passive``: spinning would count as CPU time),
    provided every sample carries the training CPU clock's position (its 4th column; older
    records have 3) and a CPU time > 0; else wall time."""
    cpu_ok = samples and all(len(s) >= 4 and s[2] > 0 for s in samples)
    if cpu_ok and (threads == 1 or passive):
        return CLOCK_CPU
    return CLOCK_WALL


def unit_series(samples: list[list[float]], clock: str) -> tuple[np.ndarray, np.ndarray]:
    """``(positions [m], reference seconds [m])`` of ``[train_s, wall_s, cpu_s, train_cpu_s]``
    sample rows on ``clock``: training CPU positions and the reference's CPU seconds, or
    training wall positions and its wall seconds."""
    a = np.asarray([s[:4] if clock == CLOCK_CPU else s[:3] for s in samples], dtype=float)
    if clock == CLOCK_CPU:
        return a[:, 3], a[:, 2]
    if clock != CLOCK_WALL:
        raise ValueError(f"unit clock must be {CLOCK_CPU!r} or {CLOCK_WALL!r}, got {clock!r}")
    return a[:, 0], a[:, 1]


def ref_units_at(times, samples_t, samples_r, half_window: int = HALF_WINDOW) -> np.ndarray:
    """Cumulative cost in reference units at each training-clock time of ``times`` (one clock
    throughout: wall seconds, or CPU seconds for a CPU unit clock).

    The training clock ``[0, T]`` is cut at the midpoints between consecutive sample times;
    each piece costs its wall seconds over the local reference (:func:`local_reference`) of the
    sample it holds: cost(T) = ∫_0^T dt / r̃(t). A load factor L(t) that stretches both the
    step and the reference leaves it unchanged (dt and r̃ both scale by L).

    Args:
        times: ``[n]`` training seconds (non-decreasing), e.g. a curve's checkpoints.
        samples_t: ``[m]`` training-clock positions at which the reference was sampled.
        samples_r: ``[m]`` the reference's seconds at those samples.

    Returns:
        ``[n]`` reference units spent by each of ``times``.
    """
    t = np.asarray(times, dtype=float)
    st = np.asarray(samples_t, dtype=float)
    order = np.argsort(st, kind="stable")
    st = st[order]
    rl = local_reference(np.asarray(samples_r, dtype=float)[order], half_window)
    if st.shape != rl.shape:
        raise ValueError(f"samples_t {st.shape} and samples_r {rl.shape} differ in length")
    return (coverage(t, st) / rl).sum(axis=1)


def coverage(times: np.ndarray, st: np.ndarray) -> np.ndarray:
    """``[n, m]`` training seconds up to each of ``times`` that fall in each sample's piece of
    the clock (sorted sample times ``st``; piece k spans the midpoints around sample k)."""
    edges = np.concatenate([[-np.inf], (st[1:] + st[:-1]) / 2, [np.inf]])
    lo = np.maximum(edges[:-1], 0.0)
    return np.clip(times[:, None] - lo[None, :], 0.0, np.maximum(edges[1:] - lo, 0.0)[None, :])


def idle_reference_s(samples_cpu, threads: int = 1) -> float:
    """The reference's wall time on an idle machine, estimated from its CPU time: the median
    process CPU seconds of a sample over the threads it ran on. On an idle machine a sample's
    CPU time per thread is its wall time (measured: 6.95 vs 7.03 ms); time-slicing with other
    processes (a shared core) stretches the wall time, much less the CPU time, so this holds
    under such load where the wall time would not. The least CPU time is steadier under load
    but about a third below the idle wall time (docs/design.md §10)."""
    c = np.asarray(samples_cpu, dtype=float)
    if c.size == 0 or threads < 1:
        raise ValueError(f"need reference CPU samples and threads >= 1, got {c.size}, {threads}")
    return float(np.median(c)) / threads


@dataclass
class CellCost:
    """A run's cost at each curve checkpoint and at the end."""

    ref_units: list[float]  # at each of the times asked for
    idle_s: list[float]  # ref_units × idle reference seconds
    idle_reference_s: float
    median_reference_s: float  # on the unit clock
    clock: str = CLOCK_WALL  # the unit clock (CLOCK_CPU or CLOCK_WALL)


def cell_cost(
    times,
    samples: list[list[float]],
    calibration: list[list[float]],
    threads: int = 1,
    cpu_times=None,
    passive: bool = False,
) -> CellCost:
    """Reference units and idle seconds at ``times`` (training wall seconds) from a run's raw
    reference samples (``[train_s, wall_s, cpu_s, train_cpu_s]`` rows) and its calibration
    samples (``[wall_s, cpu_s]``, taken before training; they join the idle estimate, never the
    local unit), the reference having run at ``threads`` torch threads. With ``cpu_times`` (the
    training CPU seconds at the same points) and one thread, or more with sleeping workers
    (``passive``), the units are read on the CPU clock (:func:`unit_clock`)."""
    if not samples:
        raise ValueError("no interleaved reference samples")
    clock = unit_clock(samples, threads, passive) if cpu_times is not None else CLOCK_WALL
    positions, ref = unit_series(samples, clock)
    units = ref_units_at(cpu_times if clock == CLOCK_CPU else times, positions, ref)
    idle = idle_reference_s([s[2] for s in samples] + [c[1] for c in calibration], threads)
    return CellCost(
        units.tolist(), (units * idle).tolist(), idle, float(np.median(ref)), clock=clock
    )


def cost_replicates(
    times, samples: list[list[float]], n: int, rng: np.random.Generator, clock: str = CLOCK_WALL
) -> np.ndarray:
    """``[n, len(times)]`` bootstrap replicates of :func:`ref_units_at` on ``clock`` (``times``
    on that clock): each replicate resamples the reference samples inside every rolling window
    (the timing noise of the unit), keeping their positions on the training clock (the load
    they followed)."""
    st, sr = unit_series(samples, clock)
    order = np.argsort(st, kind="stable")
    st, sr = st[order], sr[order]
    idx, count = _windows(sr.size, HALF_WINDOW)
    # each window resampled with replacement: a draw among its own `count` members per slot
    pick = np.floor(rng.random((n, *idx.shape)) * count[None, :, None]).astype(int)
    rows = np.arange(sr.size)[:, None]
    members = idx[rows, np.minimum(pick, idx.shape[1] - 1)]  # [n, m, w]
    drawn = sr[members]
    valid = np.arange(idx.shape[1])[None, None, :] < count[None, :, None]
    rl = np.nanmedian(np.where(valid, drawn, np.nan), axis=-1)  # [n, m]
    return (1.0 / rl) @ coverage(np.asarray(times, dtype=float), st).T


def cost_to_target(curve: list[dict], target: float, key: str = "ref_units") -> float | None:
    """Cost (``key`` of the first checkpoint whose PSNR ≥ ``target``), or None if never."""
    for p in curve:
        if p.get(key) is not None and math.isfinite(p["psnr"]) and p["psnr"] >= target:
            return float(p[key])
    return None


def psnr_at_cost(curve: list[dict], cost: float, key: str = "ref_units") -> float | None:
    """PSNR at ``cost``, linear between the two checkpoints around it (the curve read as the
    run's progress between them); None when the run never spent that much or has no checkpoint
    that early (never extrapolates)."""
    if not curve or curve[-1].get(key) is None or curve[-1][key] < cost or curve[0][key] > cost:
        return None
    return float(np.interp(cost, [p[key] for p in curve], [p["psnr"] for p in curve]))


def equal_cost_steps(ref_steps: int, ref_units: float, target_units: float) -> int:
    """Steps that spend ``target_units`` reference units, scaled from a run that spent
    ``ref_units`` in ``ref_steps`` steps (≥ 1)."""
    if ref_steps < 1 or not ref_units > 0 or not target_units > 0:
        raise ValueError(
            f"equal cost needs ref_steps >= 1 and costs > 0, got {ref_steps}, {ref_units}, "
            f"{target_units}"
        )
    return max(1, round(ref_steps * target_units / ref_units))
