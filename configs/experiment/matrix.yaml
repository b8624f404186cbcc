# @package _global_
# The whole matrix: every field x every integrator on the generated scenes.
# `nvs-bench -m experiment=matrix budget=standard`
defaults:
  - override /budget: quick

# Every field: each with the integrators its config's sweep_with names (bench/config/catalog.py).
restrict_pairs: true
# Each sweep keeps its own records (its report reads exactly these).
results_dir: results/matrix

hydra:
  sweeper:
    params:
      scene: lego_truck,lego_brick,lego_glass
      field: ${every:field}             # all but *_paper, seed-study variants (bench/config/catalog.py)
      integrator: ${every:integrator}   # all but *_paper
      seed: 0,1,2   # three seeds: paired comparisons cover seed-to-seed spread
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: matrix
      at_times: [5, 10, 20]   # 'PSNR at T s' tables from the anytime curves
      out_dir: reports
      overwrite: false   # a committed report is replaced only with hydra.callbacks.report.overwrite=true
