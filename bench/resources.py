"""What a cell's process runs with and uses: its device, its torch threads, whether it shows a
progress bar, and its peak memory."""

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
