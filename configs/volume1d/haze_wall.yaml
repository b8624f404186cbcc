# The wall (wall.yaml) behind a faint haze: sigma = 1e-4 instead of 0 in front of and behind the
# slab, so there is no gap where sigma = 0 but a stretch where N samples at opacity quantiles
# land with probability ~N * 2e-4. For the 1D study's SIGMA_FLOOR table (reports/oned.md): the
# plain estimator is unbiased here, but only while the floor (below which the IFT's 1/sigma is
# damped) is at or below 1e-4.
name: haze_wall
t: [2.0, 3.98, 4.0, 4.1, 4.12, 6.0]
sigma: [1.0e-4, 1.0e-4, 100.0, 100.0, 1.0e-4, 1.0e-4]
rgb:
  - [0.50, 0.50, 0.50]
  - [0.95, 0.55, 0.10]
  - [0.90, 0.50, 0.15]
  - [0.10, 0.30, 0.90]
  - [0.10, 0.30, 0.90]
  - [0.50, 0.50, 0.50]
