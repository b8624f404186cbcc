# DVGO, CPU quick scale: coarse 33^3 density + RGB grids for the first 15 % of training, then
# fine density + 8 features with a 1x32 MLP (view SH degree 1), fine grids started from the
# coarse density and scaled 33 -> 65 at 30 %. Tuned on lego_truck 64x64 (about 31.5 dB test
# PSNR after 550 steps, 80-120 s on one shared CPU thread).
name: dvgo
impl:
  _target_: nvsbench.methods.fields.dvgo.DVGO
  coarse_resolution: 33
  coarse_frac: 0.15
  fine_resolutions: [33, 65]
  fine_upsample_at: [0.3]
  feature_dim: 8
  view_degree: 1
  hidden: 32
  mlp_layers: 1
  alpha_init_coarse: 1.0e-2
  alpha_init_fine: 1.0e-2
  mask_alpha_threshold: 1.0e-2
  mask_dilation: 1
  fine_init_from_coarse: true
  lr_density: 1.0
  lr_color: 0.1
  lr_features: 0.1
  lr_mlp: 0.005
optim:
  lr: 0.1
  lr_final: 0.01
  batch_rays: 4096
steps:
  smoke: 20
  quick: 200
  standard: 550
  paper: 20000
