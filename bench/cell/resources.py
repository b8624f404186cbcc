"""What a cell's process runs with and uses: its device, its torch threads, the vector width of
torch's CPU kernels, whether it shows a progress bar, and its peak memory."""

from __future__ import annotations

import os
import sys
import threading

import torch
from omegaconf import DictConfig

# How often the peak-memory monitor samples the resident set size.
MEMORY_SAMPLE_S = 0.05


def resolve_device(name: str) -> str:
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device={name!r} requested but CUDA is not available; use device=cpu")
    return name


def resolve_threads(cfg: DictConfig) -> int:
    """Torch threads for this job: ``threads`` if set, else cores / parallel jobs (≥ 1).

    Oversubscribing the cores (every joblib worker using all of them) slows training several
    times over (docs/design.md §11).
    """
    if cfg.get("threads"):
        return int(cfg.threads)
    n_jobs = int(cfg.get("n_jobs") or 1)
    return max(1, (os.cpu_count() or 1) // max(n_jobs, 1))


# cpu_kernels: which vector width torch's CPU kernels dispatch to (docs/design.md §12).
CPU_KERNELS = ("reproducible", "fast")
# torch reads this variable once, at its first CPU kernel dispatch, and keeps that width.
CAPABILITY_ENV = "ATEN_CPU_CAPABILITY"
# The width ``reproducible`` pins on an x86 CPU that has wider kernels (AVX-512): the one the
# committed reports ran at, and the widest every x86-64 CPU of the last decade has.
REPRODUCIBLE_CAPABILITY = "avx2"
_pinned_here = False  # this process set CAPABILITY_ENV itself (an earlier cell's pin)


def _cpu_has_avx512_and_avx2() -> bool:
    """The CPU's own flags (cpuinfo, not torch's dispatch, which this must not fix early)."""
    cpu = getattr(torch, "cpu", None)
    has2, has512 = (getattr(cpu, f"_is_avx{n}_supported", None) for n in (2, 512))
    if has2 is not None and has512 is not None:
        return bool(has2()) and bool(has512())
    try:
        with open("/proc/cpuinfo") as f:
            flags = f.read().split()
    except OSError:
        return False
    return "avx2" in flags and "avx512f" in flags


def pin_cpu_kernels(mode: str) -> str:
    """Set the vector width of torch's CPU kernels for this process; return the one in effect
    (``torch.backends.cpu.get_cpu_capability()``: ``AVX2``, ``AVX512``, ``DEFAULT``, ...).

    ``reproducible``: torch's AVX2 kernels on an x86 CPU that also has AVX-512 (some kernels
    round differently at 512 bits, which moves quick-budget cells by up to 0.4 dB), so every
    x86-64 machine with AVX2 gives the same numbers; elsewhere torch's own choice. ``fast``: the
    widest kernels the CPU has. An ``ATEN_CPU_CAPABILITY`` set in the environment wins in both
    modes. torch fixes the width at its first CPU kernel dispatch, so this runs before any
    tensor work; a process whose width can no longer follow ``mode`` is refused (ValueError).
    """
    global _pinned_here
    if mode not in CPU_KERNELS:
        raise ValueError(f"cpu_kernels={mode!r}: choose one of {', '.join(CPU_KERNELS)}")
    if mode == "fast" and _pinned_here:
        raise ValueError(
            f"cpu_kernels=fast: an earlier cell of this process pinned torch's CPU kernels to "
            f"{REPRODUCIBLE_CAPABILITY.upper()}; run the fast cells in a process of their own"
        )
    if mode == "reproducible" and CAPABILITY_ENV not in os.environ and _cpu_has_avx512_and_avx2():
        os.environ[CAPABILITY_ENV] = REPRODUCIBLE_CAPABILITY
        _pinned_here = True
    capability = torch.backends.cpu.get_cpu_capability()
    wanted = os.environ.get(CAPABILITY_ENV)
    if wanted and wanted.upper() != capability.upper():
        raise ValueError(
            f"cpu_kernels={mode}: torch's CPU kernels already run at {capability} in this "
            f"process, not {CAPABILITY_ENV}={wanted}; set {CAPABILITY_ENV} before the process "
            "starts"
        )
    return capability


def resolve_progress(value) -> bool:
    """``progress=auto`` shows the bar only on an interactive terminal."""
    if value == "auto":
        return sys.stderr.isatty()
    return bool(value)


class PeakMemory:
    """Peak resident memory of this process during a block (Linux /proc; ru_maxrss fallback)."""

    def __enter__(self):
        self.peak = self._rss()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()
        if torch.cuda.is_available():
            torch.cuda.reset_peak_memory_stats()
        return self

    def _watch(self):
        while not self._stop.wait(MEMORY_SAMPLE_S):
            self.peak = max(self.peak, self._rss())

    @staticmethod
    def _rss() -> int:
        try:
            with open("/proc/self/statm") as f:
                return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
        except OSError:
            import resource

            return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())
        self.cuda_peak = torch.cuda.max_memory_allocated() if torch.cuda.is_available() else None
        return False
