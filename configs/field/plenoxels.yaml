# Plenoxels, CPU quick scale: density + SH degree 2 on a 33 -> 65 vertex grid (upsampled at
# 10 % of training, after the first pruning), pruned at 10 / 30 / 55 / 80 %, sampled TV on
# density and SH. Adam with per-tensor rates (the paper uses RMSProp: rmsprop_beta). Tuned on
# lego_truck 64x64 and lego_city 100x100, standard budget, quadrature, seed 0, 1 thread on a
# shared CPU: upsampling at 10 % instead of 50 % gave lego_truck 31.23 -> 32.05 dB and
# lego_city 25.84 -> 28.50 dB (dvgo 27.96 there), quick budget 26.75 -> 27.58 on lego_truck;
# docs/methods.md "Plenoxels on lego_city" has the other runs.
name: plenoxels
impl:
  _target_: nvsbench.methods.fields.plenoxels.Plenoxels
  resolution: 33
  upsample_to: [65]
  upsample_at: [0.1]
  sh_degree: 2
  init_density: 0.1
  prune_at: [0.1, 0.3, 0.55, 0.8]
  prune_threshold: 0.5
  prune_dilation: 1
  tv_density: 1.0e-5
  tv_sh: 1.0e-4
  tv_voxels: 8192
  lr_density: 2.0
  lr_sh: 0.1
optim:
  lr: 0.1
  lr_final: 0.01
  batch_rays: 4096
steps:
  smoke: 20
  quick: 150
  standard: 450
  paper: 128000
