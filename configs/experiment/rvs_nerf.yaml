# @package _global_
# The opacity-inversion target on NeRF: 64-sample quadrature against ours_trapezoid and ours_mis
# (16 colour evaluations per ray each) at the standard budget on lego_truck, three seeds, all 25
# test views.
defaults:
  - override /scene: lego_truck
  - override /budget: standard

results_dir: results/rvs_nerf

hydra:
  sweeper:
    params:
      field: nerf
      integrator: quadrature,ours_trapezoid,ours_mis
      seed: 0,1,2
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: rvs_nerf
      at_times: [10, 30, 60]   # 'PSNR at T s' tables from the anytime curves
      out_dir: reports
      overwrite: false   # a committed report is replaced only with hydra.callbacks.report.overwrite=true
      extra_sections: [reports/rvs_nerf_step.md]   # the interleaved nvs-perf step times
