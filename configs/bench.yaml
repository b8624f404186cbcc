# nvs-bench: one matrix cell. Override any key on the command line; `-m` sweeps
# (see configs/experiment/).
defaults:
  - scene: lego_truck
  - field: plenoxels
  - integrator: quadrature
  - budget: quick
  - _self_
  - experiment: null   # experiment=NAME: a sweep from configs/experiment/
  # --help (configs/hydra/help/bench.yaml); console and run.log quiet unless verbose=true
  - override hydra/help: bench
  - override hydra/job_logging: bench
  - override hydra/hydra_logging: bench

task: cell            # cell | oned (the 1D integrator study, configs/oned.yaml)
seed: 0
device: auto          # auto = cuda when available, else cpu
results_dir: results  # one folder per cell below <results_dir>/<scene>/
cache_dir: .cache/datasets
rerun: false          # true: rerun a completed cell (the old record moves to history/)
threads: null         # torch threads; null = cores / n_jobs
n_jobs: 1             # parallel workers of the launcher (sets the thread split)
# true: a field runs only with the integrators its config's sweep_with names (the experiments
# that sweep every field set it; bench/config/catalog.py). Not in the cell's identity.
restrict_pairs: false
compile: false        # torch.compile the field (bench/cell/compile.py); compile_s is recorded apart
# Vector width of torch's CPU kernels: reproducible = AVX2 on an x86 CPU with AVX-512 (the same
# numbers on every x86-64 machine with AVX2; measured cost in docs/design.md §12), fast = the
# widest the CPU has. ATEN_CPU_CAPABILITY in the environment wins. Recorded, not in the hash.
cpu_kernels: reproducible
# A cell's claim.json older than this is taken over (with a warning) by another worker; on the
# same host a claim is also taken over as soon as its process is gone. Longer than any cell.
claim_timeout_s: 86400
progress: auto        # tqdm bar with loss / PSNR / rays/s: auto = on a terminal, true, false
# true (or -v): Hydra's launch lines, third-party INFO logs and a sweep's every skipped pair on
# the console (configs/hydra/*_logging/bench.yaml). Not in the cell's identity.
verbose: false
eval:
  chunk_rays: 4096
# Anytime curve: PSNR on fixed held-out pixels at checkpoints spaced geometrically in steps (the
# last step included), off the training clock and without touching the training RNG. Pixels, not
# whole views, keep its cost under 10 % of training at the quick budget.
curve:
  points: 12      # checkpoints (fewer for short runs, where rounding merges them); 0: no curve
  split: val      # held-out views: this split, or the test split when the dataset lacks it
  views: 2        # its first `views` views ...
  pixels: 512     # ... of which these many fixed pixels (same for every cell of a scene)

hydra:
  job:
    chdir: false
  run:
    dir: ${results_dir}/.hydra/run/${now:%Y%m%d-%H%M%S}
  sweep:
    dir: ${results_dir}/.hydra/multirun/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}
  callbacks:
    # After a multirun: ok / failed / skipped and each failed cell's error; nvs-bench then exits
    # 1 if any cell failed. Experiments add their report callback beside it.
    summary:
      _target_: nvsbench.bench.records.sweep.SweepSummary
