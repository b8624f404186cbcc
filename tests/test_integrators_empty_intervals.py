"""Rays whose interval is empty (near == far, e.g. clipped away by a field's ray_bounds)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from nvsbench.methods.fields.base import Field
from nvsbench.methods.integrators.hierarchical import Hierarchical
from nvsbench.methods.integrators.opacity_inversion import (
    OursHierarchical,
    OursTrapezoid,
    OursUnbiased,
)
from nvsbench.methods.integrators.quadrature import Quadrature
from nvsbench.methods.rays import Rays


class Blob(Field):
    """A learnable Gaussian blob of density with constant learnable colour (no exact Λ)."""

    def __init__(self):
        super().__init__()
        self.log_scale = nn.Parameter(torch.tensor(1.0))
        self.colour = nn.Parameter(torch.tensor([0.2, 0.5, 0.8]))

    def density(self, x):
        return self.log_scale.exp() * torch.exp(-4.0 * (x * x).sum(-1))

    def forward(self, x, d):
        return self.density(x), self.colour.expand(*x.shape[:-1], 3)


@pytest.mark.parametrize(
    "integrator",
    [
        Quadrature(16),
        Hierarchical(n_coarse=8, n_fine=8),
        OursTrapezoid(8, n_density=16),
        OursUnbiased(8, n_density=16),
        OursHierarchical(8, n_density=16),
    ],
    ids=lambda i: i.name,
)
@pytest.mark.parametrize("train", [True, False])
def test_empty_intervals_give_zero_and_finite_gradients(integrator, train):
    field = Blob()
    o = torch.tensor([[0.0, 0.0, 3.0]]).repeat(4, 1)
    d = torch.tensor([[0.0, 0.0, -1.0]]).repeat(4, 1)
    near = torch.tensor([2.0, 2.5, 2.0, 3.0])
    far = torch.tensor([4.0, 2.5, 4.0, 3.0])  # rays 1 and 3 are empty
    out = integrator.render(
        field, Rays(o, d), near, far, train=train, generator=torch.Generator().manual_seed(0)
    )
    assert torch.isfinite(out.rgb).all() and torch.isfinite(out.opacity).all()
    assert torch.isfinite(out.depth).all()
    assert out.rgb[[1, 3]].abs().max() == 0 and out.opacity[[1, 3]].abs().max() == 0
    assert out.opacity[0] > 0.5
    (out.rgb.sum() + out.opacity.sum()).backward()
    for p in field.parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all()


@pytest.mark.parametrize(
    "integrator",
    [OursTrapezoid(8, n_density=16), OursUnbiased(8, n_density=16), OursHierarchical(8, 16)],
    ids=lambda i: i.name,
)
def test_empty_rays_beside_live_ones_change_nothing_for_the_live_ones(integrator):
    """Each live ray renders as it would alone, however many rays around it are empty; a batch
    of empty rays only renders nothing."""
    field = Blob()
    o = torch.tensor([[0.0, 0.0, 3.0], [0.0, 0.0, 3.0], [0.3, 0.0, 3.0], [0.0, 0.0, 3.0]])
    d = torch.tensor([[0.0, 0.0, -1.0]]).repeat(4, 1)
    near = torch.tensor([2.0, 2.5, 2.0, 3.0])
    far = torch.tensor([4.0, 2.5, 4.0, 3.0])  # rays 1 and 3 are empty; 0 and 2 differ
    with torch.no_grad():
        mixed = integrator.render(field, Rays(o, d), near, far, train=False)
        live = torch.tensor([0, 2])
        alone = integrator.render(field, Rays(o[live], d[live]), near[live], far[live], train=False)
        empty = torch.tensor([1, 3])
        none = integrator.render(
            field, Rays(o[empty], d[empty]), near[empty], far[empty], train=False
        )
    torch.testing.assert_close(mixed.rgb[live], alone.rgb)
    assert (mixed.rgb[live] > 0).all()
    assert none.rgb.abs().max() == 0 and none.opacity.abs().max() == 0


def test_use_exact_names_the_missing_capability():
    assert OursTrapezoid(8, use_exact=True).missing_capabilities(Blob()) == ["ExactOpticalDepth"]
    assert OursTrapezoid(8).missing_capabilities(Blob()) == []
