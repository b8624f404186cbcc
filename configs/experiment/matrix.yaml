# @package _global_
# The whole matrix: every field x every integrator on the generated scenes.
# `nvs-bench -m experiment=matrix budget=standard`
defaults:
  - override /budget: quick

# Each sweep keeps its own records (its report reads exactly these).
results_dir: results/matrix

hydra:
  sweeper:
    params:
      scene: lego_truck,lego_brick,lego_glass
      field: nerf,nerf_sh,nsvf,dvgo,plenoxels,ngp,ours_grid
      integrator: quadrature,hierarchical,ours_trapezoid,ours_unbiased,ours_hierarchical,ours_mis
      seed: 0,1,2   # three seeds: paired comparisons cover seed-to-seed spread
  callbacks:
    report:
      _target_: nvsbench.bench.report.ReportCallback
      name: matrix
      at_times: [5, 10, 20]   # 'PSNR at T s' tables from the anytime curves
      out_dir: reports
