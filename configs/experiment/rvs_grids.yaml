# @package _global_
# The density gradient on exact-optical-depth grids: ours_grid and plenoxels x {quadrature,
# ours_unbiased, ours_mis} at the standard budget on lego_truck (issue 12: ours_mis should be no
# worse than ours_unbiased). `nvs-bench -m experiment=rvs_grids`
defaults:
  - override /scene: lego_truck
  - override /budget: standard

results_dir: results/rvs_grids

# The committed report's thread count (cells move with it: docs/design.md §12), so the
# command in its header repeats its numbers on any machine.
threads: 1
hydra:
  sweeper:
    params:
      field: ours_grid,plenoxels
      integrator: quadrature,ours_unbiased,ours_mis
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: rvs_grids
      question: "On the exact-optical-depth grids (ours_grid, Plenoxels), is opacity inversion's density gradient (ours_unbiased, ours_mis) as good as quadrature's?"
      at_times: [20, 60, 120, 180]   # 'PSNR at T s' tables from the anytime curves
      out_dir: reports
      overwrite: false   # a committed report is replaced only with hydra.callbacks.report.overwrite=true
