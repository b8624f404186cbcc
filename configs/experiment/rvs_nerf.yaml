# @package _global_
# The opacity-inversion target on NeRF: 64-sample quadrature against ours_trapezoid and ours_mis
# (16 colour evaluations per ray each) at the standard budget on lego_truck, three seeds, all 25
# test views.
defaults:
  - override /scene: lego_truck
  - override /budget: standard

results_dir: results/rvs_nerf

# The committed report's thread count (cells move with it: docs/design.md §12), so the
# command in its header repeats its numbers on any machine.
threads: 1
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
      question: "On NeRF at the standard budget, do the opacity-inversion estimators (16 colour evaluations a ray) match 64-sample quadrature, over three seeds?"
      at_times: [10, 30, 60]   # 'PSNR at T s' tables from the anytime curves
      out_dir: reports
      overwrite: false   # a committed report is replaced only with hydra.callbacks.report.overwrite=true
      extra_sections: [reports/rvs_nerf_step.md]   # the interleaved nvs-perf step times
