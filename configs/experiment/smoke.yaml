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

# Every field: each with the integrators its config's sweep_with names (bench/config/catalog.py).
restrict_pairs: true
# Each sweep keeps its own records (its report reads exactly these).
results_dir: results/smoke

hydra:
  sweeper:
    params:
      field: ${every:field}             # all but *_paper, seed-study variants (bench/config/catalog.py)
      integrator: ${every:integrator}   # all but *_paper
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: smoke
      at_times: [1, 2]   # 'PSNR at T s' tables from the anytime curves
      out_dir: ${results_dir}
