# RVS colour (ours_unbiased: stratified Monte Carlo at opacity quantiles) with a density gradient
# that converges: the quantile samples plus uniform_fraction·n_color samples uniform in t, mixed
# by multiple importance sampling (methods/integrators/ours_mis.py). n_color colour evaluations
# per ray in training; at evaluation (no gradient) all n_color go to quantiles.
name: ours_mis
n_color: 16
impl:
  _target_: nvsbench.methods.integrators.ours_mis.OursMIS
  n_samples: ${..n_color}
  uniform_fraction: 0.25
  n_density: 16         # spline knots equally spread on [near, far] (stratified in training)
  n_refine: 24          # + knots at opacity strata of that spline (see OpacitySource)
  knot_jitter: true
