"""Volume-rendering integrators (DESIGN §5): pure functions on tensors plus thin classes.

``compositing`` (alpha compositing, stratified bins), ``sampling`` (inverse-CDF sampling),
``inversion`` (opacity inversion: bisection, closed-form spline inverse, implicit-function
gradient), ``estimators`` (trapezoid / stratified estimators in opacity space) and the
integrators ``Quadrature``, ``Hierarchical``, ``OursTrapezoid``, ``OursUnbiased``,
``OursHierarchical``, all with ``render(field, rays, near, far, *, train, generator)``.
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
