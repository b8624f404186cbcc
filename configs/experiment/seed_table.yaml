# @package _global_
# The seed's "linear layer + square activation" study: original NeRF (simplified), NeRF +
# square activation, Fourier features + square, non-spatial 15 features, spatial progressive
# upsampling (ours_grid), plus 15 vs 31 grid points; each with quadrature and ours_trapezoid.
defaults:
  - override /scene: lego_truck
  - override /budget: quick

# Each sweep keeps its own records (its report reads exactly these).
results_dir: results/seed_table

hydra:
  sweeper:
    params:
      field: nerf,nerf_square,fourier_square,fourier15,ours_grid,ours_grid15,ours_grid31
      integrator: quadrature,ours_trapezoid
  callbacks:
    report:
      _target_: nvsbench.bench.report.ReportCallback
      name: seed_table
      out_dir: reports
