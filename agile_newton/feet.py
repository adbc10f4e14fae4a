"""Foot contact with the course: which toe spheres touch the surface below them.

One rule for the environment (batched over envs and feet) and the analysis of a recorded
episode: a toe sphere touches when its bottom is within :data:`FOOT_CONTACT_CLEARANCE` of the
course surface below its centre, which is the ground (z = 0) outside the gap, the hurdle's top
over the hurdle wall (hurdle course) and nothing over the rest of the gap. No foot touching is
flight.
"""

from __future__ import annotations

import math

import torch

from .course import HURDLE_THICKNESS

FOOT_CONTACT_CLEARANCE = 0.01
"""A toe sphere whose bottom is within this height of the surface below it touches it [m]."""

Value = float | torch.Tensor
"""A scalar or a tensor that broadcasts against the feet's x coordinates."""


def surface_height(
    x: torch.Tensor, *, gap_start: Value, gap_size: Value, hurdle_height: Value = 0.0
) -> torch.Tensor:
    """Height of the course top below ``x`` [m].

    Args:
        x: Positions along the course [m].
        gap_start: Gap start [m], broadcasting against ``x`` (e.g. ``(E, 1)`` per env).
        gap_size: Gap size [m], likewise.
        hurdle_height: Hurdle top above the ground [m], likewise; 0 without a hurdle.

    Returns:
        0 on the ground, ``hurdle_height`` over the hurdle wall (centred in the gap,
        :data:`~agile_newton.course.HURDLE_THICKNESS` thick, where ``hurdle_height > 0``) and
        ``-inf`` over the open gap; the shape of ``x`` broadcast against the others.
    """
    start, size, height = (
        torch.as_tensor(v, dtype=x.dtype, device=x.device) for v in (gap_start, gap_size, hurdle_height)
    )
    in_gap = (x > start) & (x < start + size)
    on_hurdle = (height > 0.0) & ((x - (start + 0.5 * size)).abs() <= 0.5 * HURDLE_THICKNESS)
    ground = torch.where(in_gap, -math.inf, torch.zeros_like(x))
    return torch.where(on_hurdle, height, ground)


def foot_contacts(
    feet: torch.Tensor,
    radius: torch.Tensor,
    *,
    gap_start: Value,
    gap_size: Value,
    hurdle_height: Value = 0.0,
    clearance: float = FOOT_CONTACT_CLEARANCE,
) -> torch.Tensor:
    """Which toe spheres touch the course.

    Args:
        feet: Toe sphere centres ``(..., F, 3)`` [m] in the course frame.
        radius: Toe sphere radii ``(F,)`` [m].
        gap_start: Gap start [m], a scalar or broadcasting against ``feet[..., 0]`` (``(E, 1)``
            for per-env gaps of ``(E, F, 3)`` feet).
        gap_size: Gap size [m], likewise.
        hurdle_height: Hurdle height [m], likewise; 0 without a hurdle.
        clearance: Largest height of a sphere's bottom above the surface that counts as contact [m].

    Returns:
        ``(..., F)`` bool.
    """
    surface = surface_height(
        feet[..., 0], gap_start=gap_start, gap_size=gap_size, hurdle_height=hurdle_height
    )
    return feet[..., 2] - radius - surface <= clearance


def far_side_contacts(
    feet: torch.Tensor,
    radius: torch.Tensor,
    *,
    gap_start: Value,
    gap_size: Value,
    clearance: float = FOOT_CONTACT_CLEARANCE,
) -> torch.Tensor:
    """Which toe spheres touch the ground past the gap's far edge: where a leap lands.

    Args:
        feet: Toe sphere centres ``(..., F, 3)`` [m] in the course frame.
        radius: Toe sphere radii ``(F,)`` [m].
        gap_start: Gap start [m], a scalar or broadcasting against ``feet[..., 0]``.
        gap_size: Gap size [m], likewise.
        clearance: Largest height of a sphere's bottom above the ground that counts as contact [m].

    Returns:
        ``(..., F)`` bool.
    """
    far = torch.as_tensor(gap_start, dtype=feet.dtype, device=feet.device) + gap_size
    return (feet[..., 0] >= far) & (feet[..., 2] - radius <= clearance)
