"""The record of one first episode: body poses, motor records and mentor-target state per policy step.

A recorder of a :class:`~agile_newton.env.MentorEnv` run fills it; the episode analysis
(:mod:`agile_newton.analysis`) reads it.

Time base of a record: policy step ``k`` (``k = 1 .. L`` for an episode of ``L`` steps) ends at
``t = k dt``, ``dt`` = 10 ms. Body poses are sampled at the start of every step, ``t = (k - 1) dt``
(the pose after the last step is lost to the env's automatic reset); motor records and forward
velocity are those of the step's last physics step, at ``t = k dt``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["OUTCOMES", "EpisodeRecord"]

OUTCOMES: tuple[str, ...] = ("success", "fell_into_gap", "fell_over", "nonfinite", "overflow", "timeout")
"""How a first episode can end: by the env's ``info`` flag of that name, or at the time limit."""


@dataclasses.dataclass(frozen=True)
class EpisodeRecord:
    """One recorded first episode of ``L`` policy steps (time base in the module docstring).

    Attributes:
        dt: Policy step [s].
        course: ``"gap"`` or ``"hurdle"``.
        gap_start: Gap start [m].
        gap_size: Gap size [m].
        hurdle_height: Hurdle height [m], 0 without a hurdle.
        use_mentor: Whether the episode had a mentor target to reach.
        mentor_target: Mentor target position [m], shape ``(3,)``.
        outcome: One of :data:`OUTCOMES`.
        episode_return: Undiscounted return.
        body_q: Body poses (position, quaternion xyzw) at the start of each step, ``(L, B, 7)``.
        collected: Whether the mentor target was reached, at the same times, ``(L,)``.
        forward_velocity: Trunk velocity along x at the end of each step [m/s], ``(L,)``.
        motor_torque: Output torque per motor [N m], ``(L, 12)``.
        motor_speed: Joint speed per motor [rad/s], ``(L, 12)``.
        mechanical_power: Mechanical output power per motor [W], ``(L, 12)``.
        electrical_power: Electrical input power per motor [W], ``(L, 12)``.
    """

    dt: float
    course: str
    gap_start: float
    gap_size: float
    hurdle_height: float
    use_mentor: bool
    mentor_target: np.ndarray
    outcome: str
    episode_return: float
    body_q: np.ndarray
    collected: np.ndarray
    forward_velocity: np.ndarray
    motor_torque: np.ndarray
    motor_speed: np.ndarray
    mechanical_power: np.ndarray
    electrical_power: np.ndarray

    @property
    def length(self) -> int:
        """Policy steps ``L``."""
        return int(self.body_q.shape[0])

    @property
    def pose_time(self) -> np.ndarray:
        """Times of :attr:`body_q` and :attr:`collected`, ``k dt`` for ``k = 0 .. L-1`` [s]."""
        return np.arange(self.length) * self.dt

    @property
    def step_time(self) -> np.ndarray:
        """Times of the motor records and :attr:`forward_velocity`, ``k dt`` for ``k = 1 .. L`` [s]."""
        return (np.arange(self.length) + 1) * self.dt
