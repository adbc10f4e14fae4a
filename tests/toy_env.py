"""A tiny batched point-mass task with the project's environment interface, for tests and smoke runs.

A point in the plane starts at the origin and must reach a target placed at a random bearing and a
distance drawn from ``target_distance``. The action (two values, clipped to [-1, 1]) is the
velocity command per axis in units of ``max_speed``. The reward mirrors the gap task's:
progress toward the target plus a bonus on reaching it,
``r_t = (d_{t-1} - d_t) + success_bonus * I(d_t <= target_radius)``; reaching the target terminates
the episode and ``episode_steps`` policy steps truncate it.

Observation layout (12 values):

* ``goal`` (0:2): target position relative to the point (m);
* ``lidar`` (2:10): 8 fake range features, beam ``j`` pointing at bearing ``2 pi j / 8``:
  ``exp(-d / 0.5) * max(0, cos(bearing_to_target - beam_bearing))``, in [0, 1];
* ``last_action`` (10:12): the previous clipped action.
"""

from __future__ import annotations

import math

import torch

__all__ = ["PointMassEnv"]


class PointMassEnv:
    """Batched 2-D point-mass reaching task; envs grouped contiguously per population member."""

    obs_layout: dict[str, tuple[int, int]] = {"goal": (0, 2), "lidar": (2, 10), "last_action": (10, 12)}
    obs_dim = 12
    action_dim = 2
    action_layout: dict[str, tuple[int, int]] = {"x": (0, 1), "y": (1, 2)}
    lidar_beams = 8
    first_member = 0

    def __init__(
        self,
        num_envs: int,
        *,
        population: int = 1,
        device: torch.device | str = "cpu",
        seed: int = 0,
        dt: float = 0.05,
        max_speed: float = 1.0,
        episode_steps: int = 40,
        target_distance: tuple[float, float] = (0.5, 1.5),
        target_radius: float = 0.1,
        success_bonus: float = 1.0,
    ) -> None:
        """Creates the envs (call :meth:`reset` before stepping).

        Args:
            num_envs: Number of envs E, a multiple of ``population``.
            population: Number of population members P.
            device: Device of all tensors.
            seed: Seed of the target generator.
            dt: Policy step (s).
            max_speed: Speed per axis at action 1 (m/s).
            episode_steps: Time limit (policy steps).
            target_distance: Range of the initial target distance (m).
            target_radius: Distance at which the target counts as reached (m).
            success_bonus: Reward on reaching the target.
        """
        if num_envs % population:
            raise ValueError(f"num_envs ({num_envs}) must be a multiple of population ({population})")
        self.num_envs = num_envs
        self.population = population
        self.device = torch.device(device)
        self.dt = dt
        self.max_speed = max_speed
        self.episode_steps = episode_steps
        self.target_distance = target_distance
        self.target_radius = target_radius
        self.success_bonus = success_bonus
        self._generator = torch.Generator(device=self.device).manual_seed(seed)
        angles = torch.arange(self.lidar_beams, device=self.device) * (2.0 * math.pi / self.lidar_beams)
        self._beams = torch.stack((angles.cos(), angles.sin()), dim=-1)
        self._position = torch.zeros(num_envs, 2, device=self.device)
        self._target = torch.zeros(num_envs, 2, device=self.device)
        self._last_action = torch.zeros(num_envs, 2, device=self.device)
        self._steps = torch.zeros(num_envs, dtype=torch.long, device=self.device)

    def _sample_targets(self) -> torch.Tensor:
        u = torch.rand(self.num_envs, 2, generator=self._generator, device=self.device)
        low, high = self.target_distance
        distance = low + (high - low) * u[:, 0]
        bearing = 2.0 * math.pi * u[:, 1]
        return distance.unsqueeze(-1) * torch.stack((bearing.cos(), bearing.sin()), dim=-1)

    def _observation(self) -> torch.Tensor:
        goal = self._target - self._position
        distance = goal.norm(dim=-1, keepdim=True)
        direction = goal / distance.clamp(min=1e-6)
        lidar = torch.exp(-distance / 0.5) * (direction @ self._beams.T).clamp(min=0.0)
        return torch.cat((goal, lidar, self._last_action), dim=-1)

    def reset(self, *, seed: int | None = None) -> torch.Tensor:
        """Starts a new episode in every env.

        Args:
            seed: Reseeds the target generator when given.

        Returns:
            Observations of shape ``(E, 12)``.
        """
        if seed is not None:
            self._generator.manual_seed(seed)
        self._position.zero_()
        self._target.copy_(self._sample_targets())
        self._last_action.zero_()
        self._steps.zero_()
        return self._observation()

    def step(
        self, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Advances every env by one policy step and auto-resets finished envs.

        Args:
            actions: Velocity commands of shape ``(E, 2)``; clipped to [-1, 1].

        Returns:
            ``(obs, reward, terminated, truncated, info)`` with ``info["final_obs"]`` (last
            observation of finished episodes) and ``info["success"]`` (target reached this step).
        """
        action = actions.clamp(-1.0, 1.0)
        previous = (self._target - self._position).norm(dim=-1)
        self._position += action * (self.max_speed * self.dt)
        self._last_action.copy_(action)
        self._steps += 1
        distance = (self._target - self._position).norm(dim=-1)
        reached = distance <= self.target_radius
        reward = previous - distance + self.success_bonus * reached.float()
        terminated = reached
        truncated = (self._steps >= self.episode_steps) & ~terminated
        final_obs = self._observation()

        done = (terminated | truncated).unsqueeze(-1)
        targets = self._sample_targets()
        self._position.masked_fill_(done, 0.0)
        self._target.copy_(torch.where(done, targets, self._target))
        self._last_action.masked_fill_(done, 0.0)
        self._steps.masked_fill_(done.squeeze(-1), 0)
        info = {"final_obs": final_obs, "success": reached}
        return self._observation(), reward, terminated, truncated, info

    def optimal_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """Scripted time-optimal controller: full speed per axis, landing on the target.

        Args:
            obs: Observations of shape ``(E, 12)``.

        Returns:
            Actions of shape ``(E, 2)`` in [-1, 1].
        """
        start, stop = self.obs_layout["goal"]
        return (obs[:, start:stop] / (self.max_speed * self.dt)).clamp(-1.0, 1.0)
