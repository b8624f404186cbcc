# NeRF 8x256 (paper scale) with a square density activation.
name: nerf_square_paper
impl:
  _target_: nvsbench.methods.fields.nerf.NeRF
  n_layers: 8
  width: 256
  skips: [4]
  pos_frequencies: 10
  dir_frequencies: 4
  color_width: 128
  density_activation: square
  density_bias: 0.0
optim:
  lr: 5.0e-4
  lr_final: 5.0e-5
  batch_rays: 4096
steps:            # per budget; paper: NeRF trains 200k iterations of 4096 rays
  smoke: 20
  quick: 200
  standard: 1200
  paper: 200000
