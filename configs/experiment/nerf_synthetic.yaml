# @package _global_
# The NeRF-synthetic suite from disk: every scene folder found under suite_root (any subset of
# chair drums ficus hotdog lego materials mic ship) x every field x the chosen integrators,
# downscaled 8x (800 -> 100 px), with the split sizes the folders carry; then the report with
# each paper's per-scene numbers beside ours (bench/stats/published.py).
#   nvs-bench -m experiment=nerf_synthetic suite_root=/data/nerf_synthetic threads=2
#   nvs-bench -m experiment=nerf_synthetic suite_root=DIR integrator=quadrature,ours_trapezoid
# One cell without -m: nvs-bench experiment=nerf_synthetic suite_root=DIR suite_scene=lego
defaults:
  - override /scene: blender
  - override /budget: standard

suite_root: null       # REQUIRED: the folder holding chair/ drums/ ... (each a Blender folder)
suite_scene: lego      # the swept scene (one of those found under suite_root)

scene:
  name: ${suite_scene}               # records go to <results_dir>/<scene>/: lego, ship, ...
  path: ${nerf_synthetic_path:${suite_root},${suite_scene}}   # checked: a clear error if absent
  downscale: 8                       # 800x800 -> 100x100
  suite: nerf_synthetic              # its path stays out of the cell's identity (scenes/suite.py)

# Every field: each with the integrators its config's sweep_with names (bench/config/catalog.py).
restrict_pairs: true
# Each sweep keeps its own records (its report reads exactly these).
results_dir: results/nerf_synthetic

hydra:
  sweeper:
    params:
      # Scenes found under suite_root; missing ones are named once and not run.
      suite_scene: ${nerf_synthetic_scenes:${suite_root}}
      field: ${every:field}             # all but *_paper, seed-study variants (bench/config/catalog.py)
      integrator: quadrature,splat   # splat: Gaussians (pairs with nothing else)
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: nerf_synthetic
      out_dir: reports
      overwrite: false   # a committed report is replaced only with hydra.callbacks.report.overwrite=true
