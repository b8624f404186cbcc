# NeRF with a square density activation (the seed's "square activation" study), CPU scale.
# L and lr as configs/field/nerf.yaml (measured there).
# lego_truck 64x64, 600 steps x 512 rays, quadrature 64, seed 0: test PSNR 27.79 dB (5 views).
name: nerf_square
impl:
  _target_: nvsbench.methods.fields.nerf.NeRF
  n_layers: 4
  width: 128
  skips: [2]
  pos_frequencies: 8
  dir_frequencies: 4
  color_width: 64
  density_activation: square
  density_bias: 0.0
optim:
  lr: 5.0e-3
  lr_final: 5.0e-4
  batch_rays: 512
steps:            # per budget (configs/budget/); standard ~ 300 s of 2-core CPU here
  smoke: 20
  quick: 200
  standard: 1200
  paper: 200000
