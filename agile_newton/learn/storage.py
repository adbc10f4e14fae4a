"""PPO's rollout storage: one fixed-length rollout of every env, and its GAE returns."""

from __future__ import annotations

import torch

__all__ = ["RolloutStorage"]


class RolloutStorage:
    """Fixed-size buffer of one rollout, every field shaped ``(T, E, ...)``.

    Observations are stored normalised (with the statistics in effect when they were acted on),
    so the first PPO epoch reproduces the behaviour policy exactly.
    """

    def __init__(
        self, num_steps: int, num_envs: int, obs_dim: int, action_dim: int, *, device: torch.device
    ) -> None:
        """Allocates the buffer.

        Args:
            num_steps: Rollout length T.
            num_envs: Number of envs E.
            obs_dim: Observation width.
            action_dim: Action width.
            device: Device of the buffer.
        """
        shape = (num_steps, num_envs)
        self.num_steps = num_steps
        self.observations = torch.zeros(*shape, obs_dim, device=device)
        self.actions = torch.zeros(*shape, action_dim, device=device)
        self.action_mean = torch.zeros(*shape, action_dim, device=device)
        self.action_std = torch.zeros(*shape, action_dim, device=device)
        self.log_probs = torch.zeros(shape, device=device)
        self.values = torch.zeros(shape, device=device)
        self.rewards = torch.zeros(shape, device=device)
        self.dones = torch.zeros(shape, dtype=torch.bool, device=device)
        self.returns = torch.zeros(shape, device=device)
        self.advantages = torch.zeros(shape, device=device)
        self.step = 0

    def compute_returns(self, last_values: torch.Tensor, *, gamma: float, lam: float) -> None:
        """Fills ``advantages`` (GAE) and ``returns`` (advantage + value).

        ``rewards`` must already include the bootstrap ``gamma * V(final_obs)`` at truncations;
        ``dones`` (terminated or truncated) stop bootstrapping from the next observation.

        Args:
            last_values: Values of the observations after the last step, shape ``(E,)``.
            gamma: Discount factor.
            lam: GAE lambda.
        """
        advantage = torch.zeros_like(last_values)
        next_values = last_values
        for t in reversed(range(self.num_steps)):
            not_done = (~self.dones[t]).float()
            delta = self.rewards[t] + gamma * not_done * next_values - self.values[t]
            advantage = delta + gamma * lam * not_done * advantage
            self.advantages[t] = advantage
            next_values = self.values[t]
        self.returns.copy_(self.advantages + self.values)
