"""Pure numerics shared by fields and integrators (docs/design.md §2, §4).

Nothing here holds parameters or knows about fields or integrators, so both layers import it
and neither imports the other:

* :mod:`~methods.numerics.interpolation`: trilinear interpolation of vertex grids (two fast
  kernels and a reference), grid resampling;
* :mod:`~methods.numerics.voxel_crossing`: the crossings of rays with the planes of a grid, and
  rays in a box's unit coordinates;
* :mod:`~methods.numerics.numpy_route`: the CPU's numpy route for flat passes over those
  crossings (tensors in and out, one switch);
* :mod:`~methods.numerics.newton`: safeguarded Newton for a monotone residual (the exact
  optical depths' inverses);
* :mod:`~methods.numerics.spline`: the piecewise-linear density spline along rays, its exact
  optical depth and closed-form inverse;
* :mod:`~methods.numerics.bisection`: the inverse of any monotone optical depth by bisection;
* :mod:`~methods.numerics.activations`: inverse softplus, truncated exp.
"""
