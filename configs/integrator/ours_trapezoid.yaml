# RVS, trapezoid rule in opacity space: n_color colour evaluations at opacity quantiles.
# Opacity from the field's exact optical_depth when it has one, else a density spline through
# n_density + n_refine density-only samples per ray. nerf, lego_truck, standard budget, seed 0:
# 16 + 24 knots 29.36 dB in 60 s of training, 64 stratified knots 29.33 dB in 97 s.
name: ours_trapezoid
n_color: 16
impl:
  _target_: nvsbench.methods.integrators.opacity_inversion.OursTrapezoid
  n_samples: ${..n_color}
  n_density: 16         # spline knots equally spread on [near, far] (stratified in training)
  n_refine: 24          # + knots at opacity strata of that spline (see OpacitySource)
  knot_jitter: true
