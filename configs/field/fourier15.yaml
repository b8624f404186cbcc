# The seed's "non-spatial, 15 features" configuration: 15 learned Gaussian Fourier features
# for density (squared), a small colour MLP.
name: fourier15
impl:
  _target_: nvsbench.methods.fields.fourier.FourierSquare
  n_features: 15
  frequencies: gaussian
  freq_std: 4.0
  learn_frequencies: true
  density_lr_mult: 10.0
  color_pos_frequencies: 6
  color_layers: 2
  color_width: 64
  dir_frequencies: 4
  seed: 0
optim:
  lr: 5.0e-3
  lr_final: 5.0e-4
  batch_rays: 512
steps:            # per budget (configs/budget/); standard ~ 300 s of 2-core CPU here
  smoke: 20
  quick: 200
  standard: 1200
  paper: 200000
