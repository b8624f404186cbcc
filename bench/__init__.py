"""The harness: one cell from config to record, sweeps, reports, the 1D study, benchmarks."""

from nvsbench.bench.cell.threads import yield_when_waiting

# before any module below imports torch (nvsbench.bench.cell.threads)
yield_when_waiting()
