# Plenoxels, CPU quick scale: density + SH degree 2 on a 33 -> 65 vertex grid (upsampled at
# 50 % of training), pruned at 10 / 30 / 55 / 80 %, sampled TV on density and SH. Adam with
# per-tensor rates (the paper uses RMSProp). Tuned on lego_truck 64x64 (about 30.8 dB test
# PSNR in 120 s on one shared CPU thread).
name: plenoxels
impl:
  _target_: nvsbench.methods.fields.plenoxels.Plenoxels
  resolution: 33
  upsample_to: [65]
  upsample_at: [0.5]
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
