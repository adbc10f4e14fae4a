"""The physics of ``TaskConfig.randomization`` drawn per env at its resets, into the simulation's model.

:class:`PhysicsDraws` holds views of the model's shape friction and trunk inertia with their values
as built, and at a reset draws each reset env's friction and trunk mass from the member's own
stream (:class:`~agile_newton.seeding.MemberStreams`, purpose ``"physics"``), so that the gap layouts
and the dropout are drawn as they are without it.
"""

from __future__ import annotations

import newton
import torch
import warp as wp

from .contact import effective_friction
from .robot import TRUNK_BODY
from .seeding import MemberStreams
from .sim import A1Sim
from .task import PhysicsRandomization


class PhysicsDraws:
    """Each env's friction and trunk mass, the simulation's or drawn at its resets.

    Args:
        sim: The simulation whose model the draws change.
        randomization: The ranges drawn from (none: the simulation's values stay).
        streams: Per-member streams of the draws.
        population: Number of members (P); member ``p`` owns envs ``[p E/P, (p+1) E/P)``.
    """

    def __init__(
        self, sim: A1Sim, randomization: PhysicsRandomization, streams: MemberStreams, population: int
    ):
        model = sim.model
        num_envs = sim.num_envs
        device = wp.device_to_torch(sim.device)
        self.randomization = randomization
        self._streams = streams
        self._population = population
        self._shape_mu = wp.to_torch(model.shape_material_mu)
        world = wp.to_torch(model.shape_world).long()
        self._shape_env = world.clamp(min=0)
        self._env_shapes = world >= 0
        starts = model.body_world_start.numpy()[:num_envs]
        self._trunk_body = torch.as_tensor(starts + TRUNK_BODY, dtype=torch.long, device=device)
        self._body_mass = wp.to_torch(model.body_mass)
        self._body_inv_mass = wp.to_torch(model.body_inv_mass)
        self._body_inertia = wp.to_torch(model.body_inertia)
        self._body_inv_inertia = wp.to_torch(model.body_inv_inertia)
        self._trunk_mass0 = self._body_mass[self._trunk_body].clone()
        self._trunk_inertia0 = self._body_inertia[self._trunk_body].clone()
        config = sim.config
        self.friction = torch.full(
            (num_envs,), effective_friction(config.robot_contact, config.course_contact), device=device
        )
        """Sliding friction of each env's shapes [-], ``(E,)``: the simulation's, or the last draw of
        ``randomization.friction``."""
        self.trunk_mass = self._trunk_mass0.clone()
        """Trunk mass of each env [kg], ``(E,)``: the model's, or with the last ``trunk_mass`` draw."""

    def draw(self, mask: torch.Tensor) -> int:
        """Draw the physics of the envs in ``mask`` ``(E,)`` into the model.

        Returns:
            The :class:`newton.ModelFlags` of what changed, for the solver's notification.
        """
        r = self.randomization
        num_envs = mask.shape[0]
        u = self._streams.rand(2, num_envs // self._population).transpose(0, 1).reshape(2, -1)
        flags = 0
        if r.friction is not None:
            lo, hi = r.friction
            self.friction = torch.where(mask, lo + u[0] * (hi - lo), self.friction)
            shapes = self._env_shapes & mask[self._shape_env]
            self._shape_mu.copy_(torch.where(shapes, self.friction[self._shape_env], self._shape_mu))
            flags |= newton.ModelFlags.SHAPE_PROPERTIES
        if r.trunk_mass is not None:
            lo, hi = r.trunk_mass
            mass = self._trunk_mass0 + lo + u[1] * (hi - lo)
            if (mass <= 0.0).any():
                raise ValueError(f"randomization.trunk_mass {r.trunk_mass} leaves the trunk without mass")
            self.trunk_mass = torch.where(mask, mass, self.trunk_mass)
            inertia = self._trunk_inertia0 * (self.trunk_mass / self._trunk_mass0)[:, None, None]
            body = self._trunk_body
            self._body_mass[body] = self.trunk_mass
            self._body_inv_mass[body] = 1.0 / self.trunk_mass
            self._body_inertia[body] = inertia
            self._body_inv_inertia[body] = torch.linalg.inv(inertia)
            flags |= newton.ModelFlags.BODY_INERTIAL_PROPERTIES
        return flags
