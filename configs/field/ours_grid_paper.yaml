# ours_grid at the scale of the seed's study on a GPU-sized budget: 33 -> 65 -> 129 vertices,
# 16 features, 2x64 MLP with view SH degree 2.
name: ours_grid_paper
impl:
  _target_: nvsbench.methods.fields.ours_grid.OursGrid
  resolution: 33
  upsample_to: [65, 129]
  upsample_at: [0.1, 0.3]
  feature_dim: 16
  view_degree: 2
  hidden: 64
  mlp_layers: 2
  init_density: 0.1
  init_feature_std: 0.1
  prune_at: [0.05, 0.2, 0.5]
  prune_threshold: 0.05
  tv_density: 0.0
  tv_features: 0.0
  lr_density: 1.0
  lr_features: 0.1
  lr_mlp: 0.005
optim:
  lr: 0.1
  lr_final: 0.01
  batch_rays: 8192
steps:
  smoke: 20
  quick: 750
  standard: 5000
  paper: 20000
