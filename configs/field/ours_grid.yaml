# ours_grid, CPU quick scale: softplus-vertex trilinear density (exact optical depth) and an
# 8-feature grid + 1x32 MLP (view SH degree 1), progressively upsampled 33 -> 65 vertices per
# axis at 25 % of training, pruned at 10 / 30 / 60 %. Tuned on lego_truck 64x64 (about 31.8 dB
# test PSNR after 750 steps, ~106 s on one shared CPU thread).
name: ours_grid
impl:
  _target_: nvsbench.methods.fields.ours_grid.OursGrid
  resolution: 33
  upsample_to: [65]
  upsample_at: [0.25]
  feature_dim: 8
  view_degree: 1
  hidden: 32
  mlp_layers: 1
  init_density: 0.1
  init_feature_std: 0.1
  prune_at: [0.1, 0.3, 0.6]
  prune_threshold: 0.05
  tv_density: 0.0
  tv_features: 0.0
  lr_density: 1.0
  lr_features: 0.1
  lr_mlp: 0.005
optim:
  lr: 0.1
  lr_final: 0.01
  batch_rays: 4096
steps:
  smoke: 20
  quick: 150
  standard: 750
  paper: 10000
