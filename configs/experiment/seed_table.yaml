# @package _global_
# The seed's "linear layer + square activation" study: original NeRF (simplified), NeRF +
# square activation, Fourier features + square, non-spatial 15 features, spatial progressive
# upsampling (ours_grid), plus 15 vs 31 grid points; each with quadrature and ours_trapezoid,
# on lego_truck and lego_city at the standard budget (28 cells).
# Same training for every variant: the MLP-family fields (nerf, nerf_square, fourier_square,
# fourier15) all take 1200 steps of 512 rays at this budget, ours_grid15 / ours_grid31 2000
# of 4096; across the two families (and ours_grid's 750) the report compares PSNR at equal
# training seconds from the anytime curves (at_times). `nvs-bench -m experiment=seed_table`
defaults:
  - override /scene: lego_truck
  - override /budget: standard

# Each sweep keeps its own records (its report reads exactly these).
results_dir: results/seed_table

# The committed report's thread count (cells move with it: docs/design.md §12), so the
# command in its header repeats its numbers on any machine.
threads: 1
hydra:
  sweeper:
    params:
      scene: lego_truck,lego_city
      field: nerf,nerf_square,fourier_square,fourier15,ours_grid,ours_grid15,ours_grid31
      integrator: quadrature,ours_trapezoid
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: seed_table
      question: "Does the linear-layer + square-activation study's ordering of NeRF variants hold with quadrature and with opacity inversion (ours_trapezoid) on both scenes?"
      at_times: [10, 30, 60]   # 'PSNR at T s' tables from the anytime curves
      out_dir: reports
      overwrite: false   # a committed report is replaced only with hydra.callbacks.report.overwrite=true
