# @package _global_
# Equal-wall-time integrator study: the equal_cost cells again, each trained for about
# budget.wall_s seconds, its steps scaled from its equal-steps record in the committed
# reports/equal_cost.records.json.gz (so the command runs as written on a fresh clone and gives
# every machine the same step counts; budget.calibrate_from=results/equal_cost calibrates from
# a local equal_cost sweep instead).
defaults:
  - override /scene: lego_truck
  - override /budget: equal_time

budget:
  calibrate_from: reports/equal_cost.records.json.gz
  # Idle seconds per reference unit from those records (the median of their reference CPU time
  # at one thread, 3.37 ms), not the budget's 7.0 ms constant: measured on an earlier machine,
  # it gave this one's cells about half the seconds asked (their own cost.idle_s: 10-12 s of
  # wall_s 20).
  idle_reference_ms: null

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
