# RVS as a hierarchical sampler: n_density density-only coarse samples (spline), n_color fine
# samples at differentiable opacity quantiles, composited by quadrature on the opacity strata.
name: ours_hierarchical
n_color: 32
impl:
  _target_: nvsbench.methods.integrators.opacity_inversion.OursHierarchical
  n_samples: ${..n_color}
  n_density: 64         # spline knots equally spread on [near, far] (stratified in training)
  n_refine: 0           # 16 + 24 refined knots made this proposal worse at the quick budget
  knot_jitter: true     # (lego_truck: nerf 14.27 dB, plenoxels 25.06, ours_grid 22.11)
