"""Perturbed starts: how each run of a program differs from the standing start at rest.

A program that only works from one exact start is chaotic, not a gait or a leap: the searches run
every program from several starts, each with its motor angles, its initial trunk velocity and its
friction drawn anew (:class:`StartPerturbation`, :class:`PerturbedStarts`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import warp as wp

__all__ = ["PerturbedStarts", "StartPerturbation"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class StartPerturbation:
    """How each start of a program differs from the standing start at rest (uniform draws)."""

    joint_noise: float = 0.05
    """Largest offset of each motor angle from the standing pose [rad]."""
    push_speed: float = 0.3
    """Largest initial trunk velocity along each horizontal axis [m/s]."""
    yaw_rate: float = 0.3
    """Largest initial yaw rate [rad/s]."""
    friction: tuple[float, float] = (0.4, 0.6)
    """Range of the friction coefficient of every shape of the start's world [-]."""


class PerturbedStarts:
    """Draws a :class:`StartPerturbation` start into every env of a ``MentorEnv``.

    A start sets the joint angles and velocities the env's resets restore, and the friction of
    every shape of its world.

    Args:
        env: The env whose resets take the starts.
        perturbation: How a start differs from the standing start at rest.
    """

    def __init__(self, env, perturbation: StartPerturbation):
        sim = env.sim
        self.env = env
        self.perturbation = perturbation
        self._initial_q = wp.to_torch(sim.initial_q)
        self._initial_qd = wp.to_torch(sim.initial_qd)
        self._standing_q = self._initial_q.clone()
        self._mu = wp.to_torch(sim.model.shape_material_mu)
        world = wp.to_torch(sim.model.shape_world).long()
        self._shape_world = world.clamp(min=0)
        self._world_shapes = world >= 0

    def draw(self, rng: np.random.Generator) -> None:
        """Draw a new perturbed start for every env (takes effect at the next reset)."""
        p, n, dev = self.perturbation, self.env.num_envs, self.env.device

        def uniform(low, high, *shape):
            return torch.as_tensor(rng.uniform(low, high, size=shape), dtype=torch.float32, device=dev)

        self._initial_q.copy_(self._standing_q)
        self._initial_q[:, 7:] += uniform(-p.joint_noise, p.joint_noise, n, self._standing_q.shape[1] - 7)
        self._initial_qd.zero_()
        self._initial_qd[:, 0:2] = uniform(-p.push_speed, p.push_speed, n, 2)
        self._initial_qd[:, 5] = uniform(-p.yaw_rate, p.yaw_rate, n)
        friction = uniform(*p.friction, n)
        self._mu.copy_(torch.where(self._world_shapes, friction[self._shape_world], self._mu))
