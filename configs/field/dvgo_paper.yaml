# DVGO at paper scale (Sun et al. 2022, synthetic-NeRF): coarse 100^3-ish density + RGB grids
# (5k of 25k steps), fine 160^3 density + 12 features, MLP 2x128, progressive scaling at
# 1k/2k/3k/4k fine steps, alpha_init 1e-6 (coarse) / 1e-2 (fine), fine starts empty.
# Resolutions are vertex counts, nested (R - 1 doubles) where possible.
name: dvgo_paper
impl:
  _target_: nvsbench.methods.fields.dvgo.DVGO
  coarse_resolution: 101
  coarse_frac: 0.2
  fine_resolutions: [41, 81, 121, 161]
  fine_upsample_at: [0.24, 0.28, 0.32]
  feature_dim: 12
  view_degree: 2
  hidden: 128
  mlp_layers: 2
  alpha_init_coarse: 1.0e-6
  alpha_init_fine: 1.0e-2
  mask_alpha_threshold: 1.0e-3
  mask_dilation: 1
  fine_init_from_coarse: false
  lr_density: 0.1
  lr_color: 0.1
  lr_features: 0.1
  lr_mlp: 0.001
optim:
  lr: 0.1
  lr_final: 0.01
  batch_rays: 8192
steps:
  smoke: 20
  quick: 550
  standard: 5000
  paper: 25000
