# @package _global_
# The README's main job: every field x every integrator on lego_truck (64x64) at the quick
# budget, then the report (reports/quick.md). `nvs-bench -m experiment=quick`
defaults:
  - override /scene: lego_truck
  - override /budget: quick

# Every field: each with the integrators its config's sweep_with names (bench/config/catalog.py).
restrict_pairs: true
# Each sweep keeps its own records (its report reads exactly these).
results_dir: results/quick
# The committed report's thread count, so that the main job repeats its numbers on any machine
# (thread count moves cells by up to 0.36 dB: docs/design.md §12); threads=null: cores / n_jobs.
threads: 2

hydra:
  sweeper:
    params:
      field: ${every:field}             # all but *_paper, seed-study variants (bench/config/catalog.py)
      integrator: ${every:integrator}   # all but *_paper
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: quick
      question: "Which field × integrator gives the best test PSNR on lego_truck at the quick budget, and at what cost? Every compatible pair, one seed."
      at_times: [5, 10, 20]   # 'PSNR at T s' tables from the anytime curves
      out_dir: reports
      overwrite: true    # the main job regenerates the committed reports/quick.md by design
      extra_sections: [reports/perf.md]   # the nvs-perf section, included when present
      html: true              # + reports/quick.html (bench/report/html.py)
