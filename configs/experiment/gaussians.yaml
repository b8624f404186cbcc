# @package _global_
# 3D Gaussians rasterised and volume-rendered: the gaussians field trained through splat and, as
# a density field, through NeRF quadrature and opacity inversion (ours_trapezoid, ours_unbiased)
# on lego_truck 64x64 at the quick budget; each trained model is also rendered by the other
# integrators (eval.also_with: one model, several renderers). Then reports/gaussians.md.
# `nvs-bench -m experiment=gaussians`
defaults:
  - override /scene: lego_truck
  - override /budget: quick
  - override /field: gaussians

results_dir: results/gaussians
threads: 1
budget:
  # Rays a step for the ray integrators (splat trains on one whole 64x64 view, 4096 pixels):
  # volume-rendering the Gaussians costs ~2 s a step at 1024 rays and 2000 Gaussians.
  batch_rays: 1024
eval:
  also_with: [splat, quadrature, ours_unbiased]

hydra:
  sweeper:
    params:
      integrator: splat,ours_unbiased,quadrature,ours_trapezoid
  callbacks:
    report:
      _target_: nvsbench.bench.report.writer.ReportCallback
      name: gaussians
      question: "3D Gaussians trained by the rasteriser or as a density field (quadrature, opacity inversion): which trains best, and how does each model render through the others?"
      at_times: [30, 60, 120, 300]   # 'PSNR at T s' tables from the anytime curves
      out_dir: reports
      overwrite: false   # a committed report is replaced only with hydra.callbacks.report.overwrite=true
