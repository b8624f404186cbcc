# NeRF-SH as in PlenOctrees (Yu et al. 2021): NeRF's 8x256 trunk with skip, SH degree 3.
name: nerf_sh_paper
impl:
  _target_: nvsbench.methods.fields.nerf_sh.NeRFSH
  n_layers: 8
  width: 256
  skips: [4]
  pos_frequencies: 10
  sh_degree: 3
  density_activation: relu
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
