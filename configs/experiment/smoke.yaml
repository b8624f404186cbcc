# @package _global_
# CI: every field x integrator on a tiny scene at the smoke budget (seconds a cell).
defaults:
  - override /scene: lego_brick
  - override /budget: smoke

scene:
  resolution: 16
  n_train: 8
  n_val: 1
  n_test: 2

# Each sweep keeps its own records (its report reads exactly these).
results_dir: results/smoke

hydra:
  sweeper:
    params:
      field: nerf,nerf_sh,nsvf,dvgo,plenoxels,ngp,ours_grid
      integrator: quadrature,hierarchical,ours_trapezoid,ours_unbiased,ours_hierarchical,ours_mis
  callbacks:
    report:
      _target_: nvsbench.bench.report.ReportCallback
      name: smoke
      at_times: [1, 2]   # 'PSNR at T s' tables from the anytime curves
      out_dir: ${results_dir}
