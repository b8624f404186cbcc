# NeRF coarse + fine with one field for both passes; n_color = n_coarse + n_fine evaluations
# per ray (coarse evaluations are reused in the fine union), n_coarse = max(min_coarse,
# round(coarse_fraction * n_color)): NeRF's 64 coarse + 128 fine is n_color=192.
# The coarse rgb is supervised via RenderOut.aux_rgb.
name: hierarchical
n_color: 96
impl:
  _target_: nvsbench.methods.integrators.hierarchical.Hierarchical
  n_color: ${..n_color}
  coarse_fraction: 0.333
  min_coarse: 2
