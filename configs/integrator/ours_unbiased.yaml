# RVS, stratified (unbiased) Monte Carlo in opacity space: one jittered quantile per stratum,
# n_color colour evaluations per ray; opacity source as for ours_trapezoid.
name: ours_unbiased
n_color: 16
impl:
  _target_: nvsbench.methods.integrators.opacity_inversion.OursUnbiased
  n_samples: ${..n_color}
  n_density: 16         # spline knots equally spread on [near, far] (stratified in training)
  n_refine: 24          # + knots at opacity strata of that spline (see OpacitySource)
  knot_jitter: true
