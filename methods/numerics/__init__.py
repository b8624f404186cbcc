"""Pure numerics shared by fields and integrators (docs/design.md §2, §4).

Nothing here holds parameters or knows about fields or integrators, so both layers import it
and neither imports the other:

* :mod:`~methods.numerics.interpolation`: trilinear interpolation of vertex grids (two fast
  kernels and a reference), grid resampling;
* :mod:`~methods.numerics.voxel_crossing`: the crossings of rays with the planes of a grid and
  the 2-point Gauss–Legendre integral of a trilinear density between them;
* :mod:`~methods.numerics.spline`: the piecewise-linear density spline along rays, its exact
  optical depth and closed-form inverse;
* :mod:`~methods.numerics.bisection`: the inverse of any monotone optical depth by bisection;
* :mod:`~methods.numerics.activations`: inverse softplus, truncated exp.
"""
