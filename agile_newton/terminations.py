"""How the mentor task's episodes end, and the trunk state the step's terms read.

:func:`read_trunk` reads the ground truth of the trunk after a physics step (:class:`Trunk`), which
the reward, the terminations, the episode statistics and the replayed starts of
:class:`~agile_newton.env.MentorEnv` read; :func:`check_termination` tells from it how each episode
ends in the step (:class:`Ending`): success, a fall into the gap or over, a physics fault, or the
time limit.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from .course import COURSE_LENGTH
from .task import TaskConfig


class Trunk(NamedTuple):
    """The trunk's state after a physics step, ``(E,)`` per field (``pos`` ``(E, 3)``)."""

    finite: torch.Tensor
    """Whether the env's coordinates and velocities are finite."""
    overflow: torch.Tensor
    """Whether a solver buffer overflowed in the step (:attr:`~agile_newton.sim.A1Sim.overflow`):
    the state came from physics steps with constraint rows or contacts left out."""
    pos: torch.Tensor
    """Trunk position [m]."""
    x: torch.Tensor
    """Position along the course [m]."""
    z: torch.Tensor
    """Height over the course surface [m]."""
    tilt: torch.Tensor
    """Angle of the trunk's up axis from the vertical [rad]."""
    over_gap: torch.Tensor
    """Whether the trunk is above the gap."""
    forward_velocity: torch.Tensor
    """Forward trunk speed [m/s]."""

    @property
    def sound(self) -> torch.Tensor:
        """Whether the physics step is one to go on from: finite, and no buffer overflowed."""
        return self.finite & ~self.overflow


def read_trunk(
    q: torch.Tensor,
    qd: torch.Tensor,
    overflow: torch.Tensor,
    *,
    gap_start: torch.Tensor,
    gap_size: torch.Tensor,
) -> Trunk:
    """The trunk after a physics step (non-finite coordinates read as 0).

    Args:
        q: Joint coordinates, ``(E, 19)`` (the trunk's position and quaternion first).
        qd: Joint velocities, ``(E, 18)``.
        overflow: ``(E,)`` bool, whether a solver buffer overflowed in the step.
        gap_start: Each env's gap start [m], ``(E,)``.
        gap_size: Each env's gap size [m], ``(E,)``.
    """
    pos = torch.nan_to_num(q[:, :3])
    quat = torch.nan_to_num(q[:, 3:7])
    up_z = 1.0 - 2.0 * (quat[:, 0] ** 2 + quat[:, 1] ** 2)
    x = pos[:, 0]
    return Trunk(
        finite=torch.isfinite(q).all(dim=1) & torch.isfinite(qd).all(dim=1),
        overflow=overflow.clone(),
        pos=pos,
        x=x,
        z=pos[:, 2],
        tilt=torch.acos(up_z.clamp(-1.0, 1.0)),
        over_gap=(x >= gap_start) & (x <= gap_start + gap_size),
        forward_velocity=torch.nan_to_num(qd[:, 0]),
    )


class Ending(NamedTuple):
    """How each episode ends in a step, ``(E,)`` bool per field."""

    success: torch.Tensor
    fell_into_gap: torch.Tensor
    fell_over: torch.Tensor
    nonfinite: torch.Tensor
    overflow: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor

    def info(self) -> dict[str, torch.Tensor]:
        """The step info's ending flags."""
        return {
            "success": self.success,
            "fell_into_gap": self.fell_into_gap,
            "fell_over": self.fell_over,
            "nonfinite": self.nonfinite,
            "overflow": self.overflow,
        }


def check_termination(trunk: Trunk, task: TaskConfig, *, timed_out: torch.Tensor) -> Ending:
    """How each episode ends in this step, if it does.

    A physics fault, a non-finite state or a buffer overflow (an env may show both), ends the
    episode and is no fall and no success; an episode that ends in no other way and is
    ``timed_out`` (``(E,)`` bool, at the time limit) is truncated.
    """
    sound = trunk.sound
    # tipping over with the trunk above the gap is the start of a fall into it
    fell_into_gap = sound & ((trunk.z < task.fall_height) | (trunk.over_gap & (trunk.tilt > task.max_tilt)))
    fell_over = (
        sound
        & ~fell_into_gap
        & ((trunk.tilt > task.max_tilt) | ((trunk.z < task.min_height) & ~trunk.over_gap))
    )
    success = sound & ~fell_into_gap & ~fell_over & (trunk.x >= COURSE_LENGTH)
    terminated = fell_into_gap | fell_over | success | ~sound
    return Ending(
        success=success,
        fell_into_gap=fell_into_gap,
        fell_over=fell_over,
        nonfinite=~trunk.finite,
        overflow=trunk.overflow,
        terminated=terminated,
        truncated=~terminated & timed_out,
    )
