# Fourier features + square activation, CPU quick scale: sigma = (sum_i w_i cos(u_i.x + v_i))^2
# with 32 learned Gaussian frequencies (closed-form optical depth: 32^2 cosines per point).
# lego_truck 64x64, 600 steps x 512 rays, quadrature 64, seed 0: test PSNR 21.22 dB (5 views).
name: fourier_square
impl:
  _target_: nvsbench.methods.fields.fourier.FourierSquare
  n_features: 32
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
