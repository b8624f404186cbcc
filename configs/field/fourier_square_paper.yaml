# Fourier features + square activation at larger scale: the fixed half-space frequency grid
# |k|_inf <= 2 (63 features, u = pi k) and a 4x128 colour MLP.
name: fourier_square_paper
impl:
  _target_: nvsbench.methods.fields.fourier.FourierSquare
  frequencies: grid
  grid_max: 2
  density_lr_mult: 10.0
  color_pos_frequencies: 10
  color_layers: 4
  color_width: 128
  dir_frequencies: 4
  seed: 0
optim:
  lr: 1.0e-3
  lr_final: 1.0e-4
  batch_rays: 1024   # closed-form optical depth holds [rays, samples, 63^2] terms
steps:            # per budget; paper: NeRF trains 200k iterations of 4096 rays
  smoke: 20
  quick: 200
  standard: 1200
  paper: 200000
