# NSVF, CPU quick scale: 16^3 initial voxels with 16-d vertex embeddings, small MLPs;
# pruning before each subdivision (16 -> 32 -> 64 voxels per axis). Tuned on lego_truck 64x64:
# softplus density (ReLU, the paper's, sometimes died at this lr: σ = 0 everywhere, white image).
name: nsvf
impl:
  _target_: nvsbench.methods.fields.nsvf.NSVF
  resolution: 16
  embed_dim: 16
  init_std: 0.1
  feature_frequencies: 2
  dir_frequencies: 4
  hidden: 64
  density_layers: 1
  color_layers: 1
  density_activation: softplus
  prune_at: [0.1, 0.3, 0.6, 0.8]
  subdivide_at: [0.3, 0.6]
  prune_gamma: 0.5
  prune_points: 4
  embed_lr_scale: 20.0
optim:
  lr: 3.0e-3
  lr_final: 3.0e-4
  batch_rays: 1024
steps:
  smoke: 20
  quick: 200
  standard: 1500
  paper: 150000
