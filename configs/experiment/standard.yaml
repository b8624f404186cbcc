# @package _global_
# The quality targets: every field with NeRF quadrature on lego_truck (64x64) and lego_city
# (100x100, the harder scene) at the standard budget, all 25 test views, three seeds (42
# cells), then reports/standard.md. `nvs-bench -m experiment=standard`
defaults:
  - override /scene: lego_truck
  - override /budget: standard

# Every field: each with the integrators its config's sweep_with names (bench/config/catalog.py).
restrict_pairs: true
# Each sweep keeps its own records (its report reads exactly these).
results_dir: results/standard

# The committed report's thread count (cells move with it: docs/design.md §12), so the
# command in its header repeats its numbers on any machine.
threads: 1
hydra:
  sweeper:
    params:
      scene: lego_truck,lego_city
      field: ${every:field}             # all but *_paper, seed-study variants (bench/config/catalog.py)
      integrator: quadrature,splat   # splat: Gaussians (pairs with nothing else)
      seed: 0,1,2   # three seeds: paired comparisons cover seed-to-seed spread
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: standard
      question: "What quality does each field reach at the standard budget with NeRF quadrature (the Gaussians with their rasteriser), on both scenes, over three seeds?"
      at_times: [10, 30, 60]   # 'PSNR at T s' tables from the anytime curves
      out_dir: reports
      overwrite: false   # a committed report is replaced only with hydra.callbacks.report.overwrite=true
