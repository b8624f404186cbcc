# Plenoxels at paper scale (Fridovich-Keil et al. 2022, synthetic): 128 -> 256 -> 512 voxels
# per axis (129 -> 257 -> 513 vertices, nested), SH degree 2, TV on density (1e-5) and SH
# (1e-3), pruning with each upsampling. The paper optimises with RMSProp (lr_sigma 3e1,
# lr_sh 1e-2); the harness uses Adam with these per-tensor rates instead.
name: plenoxels_paper
impl:
  _target_: nvsbench.methods.fields.plenoxels.Plenoxels
  resolution: 129
  upsample_to: [257, 513]
  upsample_at: [0.1, 0.2]
  sh_degree: 2
  init_density: 0.1
  prune_at: [0.099, 0.199]
  prune_threshold: 0.05
  prune_dilation: 2
  tv_density: 1.0e-5
  tv_sh: 1.0e-3
  tv_voxels: 65536
  lr_density: 1.0
  lr_sh: 0.05
optim:
  lr: 0.05
  lr_final: 0.005
  batch_rays: 5000
steps:
  smoke: 20
  quick: 450
  standard: 10000
  paper: 128000
