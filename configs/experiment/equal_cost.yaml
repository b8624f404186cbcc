# @package _global_
# Equal-cost integrator study: PSNR against colour evaluations per ray for nerf and a grid
# field, every integrator, at equal steps (experiment=equal_time then reruns them at equal wall
# time, calibrated from these records).
defaults:
  - override /scene: lego_truck
  - override /budget: quick

# Each sweep keeps its own records (its report reads exactly these).
# One torch thread: cost units on the CPU clock and idle seconds from the reference's CPU
# time (docs/design.md §10), as the committed reports ran.
threads: 1

results_dir: results/equal_cost

hydra:
  sweeper:
    params:
      field: nerf,ours_grid
      integrator: quadrature,hierarchical,ours_trapezoid,ours_unbiased,ours_hierarchical
      integrator.n_color: 4,8,16,32,64
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: equal_cost
      question: "At equal colour evaluations per ray (n_color 4–64) and equal steps, which integrator gives the best PSNR on NeRF and ours_grid?"
      out_dir: reports
      overwrite: false   # a committed report is replaced only with hydra.callbacks.report.overwrite=true
