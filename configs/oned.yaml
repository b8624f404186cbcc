# nvs-oned: the 1D integrator study (DESIGN §1, §5).
#   nvs-oned                             # results/oned/oned.md, oned.csv, oned_*.png
#   nvs-oned out=reports overwrite=true  # regenerate the committed reports/oned.md
#   nvs-oned out=DIR n_values=[8,32] seeds=5
# Hydra writes nothing into the working directory (no run dir, no .hydra, no log file).
defaults:
  - override hydra/job_logging: disabled
  - override hydra/hydra_logging: disabled
  - override hydra/help: oned
  - _self_

out: results/oned
overwrite: false   # true: write over files in out that git tracks (the committed reports/oned.*)
scenes: [fog, wall, glass]            # configs/volume1d/<name>.yaml
n_values: [4, 8, 15, 16, 31, 32, 64, 128]   # colour-evaluation budget N per ray
seeds: 20                             # stochastic estimators (train=True jitter): seeds 0..seeds-1
base_seed: 0                          # generator seed = base_seed + seed
figure_n: 16                          # budget whose sample positions the p(t) figure shows
table_n: [8, 32, 128]                 # budgets of the summary tables
# One entry per estimator: the integrator config (configs/integrator/<integrator>.yaml, with its
# n_color set to N: that config says how N splits, e.g. hierarchical's coarse_fraction), whether
# it is stochastic under train=True, and optional overrides:
#   density: {min, per_sample} -> n_density = max(min, round(per_sample N)) density-only samples
#   kwargs: fixed constructor overrides
#   gap_correction: add the analytic ΔJ (bench.oned.study.gap_correction) to the density Jacobian
estimators:
  quadrature:
    integrator: quadrature
    stochastic: true
  hierarchical:                       # n_coarse = max(2, round(N/3)), n_fine = N - n_coarse
    integrator: hierarchical
    stochastic: true
  ours_trapezoid:                     # exact optical depth of the 1D field: no density spline
    integrator: ours_trapezoid
    stochastic: false
  ours_unbiased:
    integrator: ours_unbiased
    stochastic: true
  ours_hierarchical:
    integrator: ours_hierarchical
    stochastic: true
    density: {min: 64, per_sample: 1.0}   # K = max(64, N) density-only coarse samples
  ours_unbiased_spline:               # ours_unbiased from a K-knot density spline instead of the
    integrator: ours_unbiased         # exact optical depth (what fields without one get)
    stochastic: true
    density: {min: 64, per_sample: 1.0}
    kwargs: {use_exact: false}
  ours_unbiased_dj:                   # reference: ours_unbiased's Jacobian + the analytic ΔJ of
    integrator: ours_unbiased         # the profile's known gaps (not an integrator: 1D only)
    stochastic: true
    gap_correction: true
  ours_mis:                           # N - M quantiles + M = N/4 uniform in t, MIS density path
    integrator: ours_mis
    stochastic: true
  ours_mis_half:                      # the same with M = N/2
    integrator: ours_mis
    stochastic: true
    kwargs: {uniform_fraction: 0.5}
  ours_mis_spline:                    # ours_mis from the K-knot density spline
    integrator: ours_mis
    stochastic: true
    density: {min: 64, per_sample: 1.0}
    kwargs: {use_exact: false}

# The SIGMA_FLOOR table: `estimator` with sigma_floor set to each of `floors`, beside the
# `compare` estimators (no IFT), on a profile whose gaps hold a little density.
floor_study:
  scene: haze_wall                    # configs/volume1d/haze_wall.yaml
  estimator: ours_unbiased
  floors: [0.0, 1.0e-6, 1.0e-4, 1.0e-3]
  compare: [ours_mis]
  n_values: [8, 32, 128, 1024, 10000]
  seeds: 20

hydra:
  output_subdir: null
  job:
    chdir: false
  run:
    dir: .
