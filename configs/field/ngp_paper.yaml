# Instant-NGP as in the paper (Müller et al. 2022, §4 / §5.4): L=16 levels, F=2, T=19,
# N_min=16, N_max=2048 (b ≈ 1.38), 64-wide MLPs (1 hidden density, 2 hidden colour), SH degree 3
# for directions, trunc_exp density; 128^3 occupancy grid updated every 16 steps (EMA decay 0.95,
# threshold 0.01 opacity per diag/1024 step); Adam lr 1e-2 (betas 0.9 / 0.99, eps 1e-15 in the
# harness), 2^18 samples per batch (≈ 4096 rays at NeRF-synthetic occupancy), L2 1e-6 on MLPs.
name: ngp_paper
impl:
  _target_: nvsbench.methods.fields.ngp.NGP
  n_levels: 16
  n_features: 2
  log2_table_size: 19
  base_resolution: 16
  max_resolution: 2048
  hidden: 64
  color_layers: 2
  sh_degree: 3
  density_activation: trunc_exp
  occupancy_resolution: 128
  occupancy_every: 16
  occupancy_decay: 0.95
  occupancy_opacity: 0.01
  occupancy_warmup: 0.01
  mlp_weight_decay: 1.0e-6
optim:
  lr: 1.0e-2
  lr_final: 1.0e-4
  batch_rays: 4096
steps:
  smoke: 20
  quick: 400
  standard: 1500
  paper: 30000     # nerfacc / torch-ngp NeRF-synthetic schedules (20k-35k)
