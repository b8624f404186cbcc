# NeRF-SH, CPU quick scale: 4x128 trunk, density + SH degree 2 (27 coefficients).
# L and lr as configs/field/nerf.yaml (measured there).
# lego_truck 64x64, 600 steps x 512 rays, quadrature 64, seed 0: test PSNR 26.67 dB (5 views).
name: nerf_sh
impl:
  _target_: nvsbench.methods.fields.nerf_sh.NeRFSH
  n_layers: 4
  width: 128
  skips: [2]
  pos_frequencies: 8
  sh_degree: 2
  density_activation: relu
  density_bias: 0.0
optim:
  lr: 5.0e-3
  lr_final: 5.0e-4
  batch_rays: 512
steps:            # per budget (configs/budget/); standard ~ 300 s of 2-core CPU here
  smoke: 20
  quick: 100
  standard: 1200
  paper: 200000
