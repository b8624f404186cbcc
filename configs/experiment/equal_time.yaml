# @package _global_
# Equal-wall-time integrator study: the equal_cost cells again, each trained for about
# budget.wall_s seconds (steps scaled from its equal-steps record in results/equal_cost, so
# run experiment=equal_cost first, with the same launcher settings).
defaults:
  - override /scene: lego_truck
  - override /budget: equal_time

# One torch thread: cost units on the CPU clock and idle seconds from the reference's CPU
# time (docs/design.md §10), as the committed reports ran.
threads: 1

results_dir: results/equal_time

hydra:
  sweeper:
    params:
      field: nerf,ours_grid
      integrator: quadrature,hierarchical,ours_trapezoid,ours_unbiased,ours_hierarchical
      integrator.n_color: 4,8,16,32,64
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: equal_time
      question: "At equal training time, which integrator and n_color give the best PSNR on NeRF and ours_grid?"
      out_dir: reports
      overwrite: false   # a committed report is replaced only with hydra.callbacks.report.overwrite=true
