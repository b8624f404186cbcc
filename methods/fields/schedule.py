"""Training schedules inside fields: events at fractions of the training budget."""

from __future__ import annotations

from nvsbench.methods.numerics.interpolation import as_resolution


def schedule_steps(fractions, total_steps: int) -> list[int]:
    """Fractions of training (each in [0, 1)) → the step after which each event happens.

    Schedules inside fields are fractions of ``total_steps`` so they scale with the budget;
    event ``i`` fires in ``on_step(step, total_steps)`` when ``step == schedule_steps(...)[i]``.
    """
    out = []
    for f in fractions:
        if not 0.0 <= float(f) < 1.0:
            raise ValueError(f"schedule fractions must be in [0, 1), got {list(fractions)}")
        out.append(min(int(float(f) * total_steps), total_steps - 1))
    return out


def upsample_schedule(upsample_to, upsample_at) -> tuple[list[tuple[int, int, int]], list[float]]:
    """Validated coarse-to-fine schedule: target resolutions and the fractions when each applies.

    Raises a ``ValueError`` naming both lists when their lengths differ.
    """
    to = [as_resolution(r) for r in upsample_to]
    at = [float(f) for f in upsample_at]
    if len(to) != len(at):
        raise ValueError(
            f"upsample_to {list(upsample_to)} and upsample_at {list(upsample_at)} must have "
            "the same length"
        )
    return to, at


def events_at(step: int, total_steps: int, fractions) -> list[int]:
    """Indices of the events of ``fractions`` that fire after ``step``."""
    return [i for i, s in enumerate(schedule_steps(fractions, total_steps)) if s == step]


__all__ = ["events_at", "schedule_steps", "upsample_schedule"]
