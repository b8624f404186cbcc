# NeRF stratified quadrature: n_color stratified samples per ray, C ~ sum T_i alpha_i c_i.
name: quadrature
n_color: 64            # colour (and density) evaluations per ray
impl:
  _target_: nvsbench.methods.integrators.quadrature.Quadrature
  n_samples: ${..n_color}
