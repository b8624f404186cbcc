# ours_grid with 31 grid points per axis at the end (upsampled 16 -> 31 at 25 % of training,
# nested so the field is unchanged by the upsampling), for the seed's 15 vs 31 grid-points study.
name: ours_grid31
impl:
  _target_: nvsbench.methods.fields.ours_grid.OursGrid
  resolution: 16
  upsample_to: [31]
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
  quick: 750
  standard: 2000
  paper: 10000
