# RVS as a hierarchical sampler: n_density density-only coarse samples (spline), n_color fine
# samples at differentiable opacity quantiles, composited by quadrature on the opacity strata.
name: ours_hierarchical
n_color: 32
impl:
  _target_: methods.integrators.opacity_inversion.OursHierarchical
  n_samples: ${..n_color}
  n_density: 16         # spline knots equally spread on [near, far] (stratified in training)
  n_refine: 24          # + knots at opacity strata of that spline (see OpacitySource)
  knot_jitter: true
