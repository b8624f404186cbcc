"""Volume-rendering integrators (docs/design.md §5): pure functions on tensors plus thin classes.

``compositing`` (alpha compositing, stratified bins), ``sampling`` (inverse-CDF sampling),
``inversion`` (opacity levels to optical depths, the implicit-function gradient), ``query`` (the
one place a field is evaluated), ``estimators`` (trapezoid / stratified estimators in opacity
space) and the integrators ``Quadrature``, ``Hierarchical``, ``OursTrapezoid``,
``OursUnbiased``, ``OursHierarchical``, all with ``render(field, rays, near, far, *, train,
generator)``. The solvers they share with the fields (spline inversion, bisection) are in
:mod:`methods.numerics`; what they may ask of a field is declared in :mod:`methods.fields.base`.
"""

from nvsbench.methods.integrators.base import Integrator, RenderOut
from nvsbench.methods.integrators.hierarchical import Hierarchical
from nvsbench.methods.integrators.opacity_inversion import (
    OursHierarchical,
    OursTrapezoid,
    OursUnbiased,
)
from nvsbench.methods.integrators.quadrature import Quadrature

__all__ = [
    "Integrator",
    "RenderOut",
    "Quadrature",
    "Hierarchical",
    "OursTrapezoid",
    "OursUnbiased",
    "OursHierarchical",
]
