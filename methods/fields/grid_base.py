"""The base of the fields on dense vertex grids (ours_grid, Plenoxels, DVGO): point checks,
corner lookup, masked vertex density, the prune / upsample schedule, per-group learning rates.

A grid field stores its grids over the field's box (vertex conventions in
:mod:`methods.numerics.interpolation`), evaluates a batch of points in one
:meth:`GridField.evaluate` that computes the 8 corner indices and weights once for all its
grids, and writes only that method, its grids' schedule hooks (:meth:`GridField.prune`,
:meth:`GridField.upsample`) and its parameter groups. Those whose density is the trilinear
interpolation of non-negative vertex values (``vertex_sigma()``) also mix in
:class:`~methods.fields.grid_optical_depth.ExactGridOpticalDepth`.
"""

from __future__ import annotations

from torch import Tensor

from nvsbench.methods.fields.base import Field, check_points
from nvsbench.methods.fields.schedule import events_at
from nvsbench.methods.numerics.interpolation import (
    corner_indices_weights,
    gather_interpolate,
    inside_unit_box,
)


class GridField(Field):
    """A field on dense vertex grids.

    Subclasses set ``self.lrs`` (group name → learning rate or None for the harness lr), and,
    to use the default :meth:`on_step`, ``self.prune_at``, ``self.upsample_at`` (fractions of
    training) and ``self.upsample_to`` (one resolution per upsampling); they implement
    :attr:`resolution`, :meth:`evaluate` and, when scheduled, :meth:`prune` and
    :meth:`upsample`.
    """

    lrs: dict
    prune_at: list[float] = []
    upsample_at: list[float] = []
    upsample_to: list = []

    @property
    def resolution(self) -> tuple[int, int, int]:
        """Vertices per axis of the grid points are interpolated on now."""
        raise NotImplementedError

    def evaluate(self, x: Tensor, d: Tensor | None) -> tuple[Tensor, Tensor | None]:
        """σ ``[n]`` and, when ``d`` ``[n, 3]`` is given, rgb ``[n, 3]`` at ``x`` ``[n, 3]``."""
        raise NotImplementedError

    def corners(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Normalised points ``u`` ``[n, 3]`` and their 8 corner indices / trilinear weights
        ``[n, 8]`` on the current grid (shared by all grids of that resolution)."""
        u = self.normalize(x)
        idx, w = corner_indices_weights(u, self.resolution)
        return u, idx, w

    def interpolate_vertex_sigma(self, u: Tensor, idx: Tensor, w: Tensor) -> Tensor:
        """σ ``[n]``: ``vertex_sigma()`` interpolated at the corners, 0 outside the box."""
        sigma = gather_interpolate(self.vertex_sigma().reshape(-1, 1), idx, w)[:, 0]
        return sigma * inside_unit_box(u).to(sigma.dtype)

    def density(self, x: Tensor) -> Tensor:
        """``x`` ``[..., 3]`` → σ ``[...]`` (0 outside the box and where the mask is off)."""
        check_points(x)
        return self.evaluate(x.reshape(-1, 3), None)[0].reshape(x.shape[:-1])

    def forward(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        """``x, d`` ``[..., 3]`` → ``(σ [...], rgb [..., 3])``."""
        check_points(x)
        check_points(d, "d")
        sigma, rgb = self.evaluate(x.reshape(-1, 3), d.reshape(-1, 3))
        return sigma.reshape(x.shape[:-1]), rgb.reshape(*x.shape[:-1], 3)

    def group_lr(self, lr: float, key: str) -> float:
        """The learning rate of parameter group ``key``: its configured one, else ``lr``."""
        return lr if self.lrs[key] is None else float(self.lrs[key])

    def on_step(self, step: int, total_steps: int) -> bool:
        """Prune at ``prune_at``, upsample at ``upsample_at`` (then True: new parameters)."""
        replaced = False
        for _ in events_at(step, total_steps, self.prune_at):
            self.prune()
        for i in events_at(step, total_steps, self.upsample_at):
            self.upsample(self.upsample_to[i])
            replaced = True
        return replaced

    def prune(self) -> None:
        raise NotImplementedError(f"{type(self).__name__} has no pruning")

    def upsample(self, resolution) -> None:
        raise NotImplementedError(f"{type(self).__name__} has no upsampling")


__all__ = ["GridField"]
