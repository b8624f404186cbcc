# Instant-NGP, CPU quick scale: 8 hash levels x 2 features, 2^16 rows, 8..128 resolution,
# 32^3 occupancy grid updated every 8 steps after a 15 % warm-up. Tuned on lego_truck 64x64:
# the paper's 0.01 opacity threshold (for its diag/1024 marching step) culled surfaces that were
# still forming at this coarse sample spacing; 0.002 with a longer warm-up trains stably.
name: ngp
impl:
  _target_: nvsbench.methods.fields.ngp.NGP
  n_levels: 8
  n_features: 2
  log2_table_size: 16
  base_resolution: 8
  max_resolution: 128
  hidden: 64
  color_layers: 2
  sh_degree: 3
  density_activation: trunc_exp
  occupancy_resolution: 32
  occupancy_every: 8
  occupancy_decay: 0.95
  occupancy_opacity: 0.002
  occupancy_warmup: 0.15
  mlp_weight_decay: 1.0e-6
optim:
  lr: 1.0e-2
  lr_final: 1.0e-3
  batch_rays: 1024
steps:
  smoke: 20
  quick: 200
  standard: 1500
  paper: 30000
