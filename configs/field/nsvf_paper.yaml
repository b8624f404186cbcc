# NSVF as in the paper (Liu et al. 2020, §4.1 / Appendix): ~1000 initial voxels (10^3 over the
# box), 32-d vertex embeddings, positional encoding L=6 on the embedding and L=4 on the view
# direction, 256-wide MLPs, ReLU density; self-pruning every 2500 steps of 150k with γ = 0.5,
# progressive subdivision at 5k, 25k, 75k of 150k steps; Adam lr 1e-3 with decay, 4096 rays.
name: nsvf_paper
impl:
  _target_: nvsbench.methods.fields.nsvf.NSVF
  resolution: 10
  embed_dim: 32
  init_std: 0.1
  feature_frequencies: 6
  dir_frequencies: 4
  hidden: 256
  density_layers: 3
  color_layers: 2
  density_activation: relu
  prune_at: [0.0333, 0.1667, 0.5]      # before each subdivision
  subdivide_at: [0.0333, 0.1667, 0.5]  # 5k, 25k, 75k of 150k
  prune_every: 0.016667                # 2500 of 150k steps
  prune_gamma: 0.5
  prune_points: 4
  embed_lr_scale: 1.0
optim:
  lr: 1.0e-3
  lr_final: 1.0e-4
  batch_rays: 4096
steps:
  smoke: 20
  quick: 400
  standard: 1500
  paper: 150000    # the paper trains 150k steps per scene
