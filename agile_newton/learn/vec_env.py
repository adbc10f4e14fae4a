"""The batched-environment interface the learners expect, and the sizes a trainer is built for."""

from __future__ import annotations

import dataclasses
from typing import Protocol

import torch

__all__ = ["EnvSpec", "VecEnv"]


class VecEnv(Protocol):
    """Batched environment interface the trainers expect.

    Envs are grouped contiguously per population member: member ``p`` owns envs
    ``[p * num_envs / population, (p + 1) * num_envs / population)``. Done envs are reset
    automatically; ``info["final_obs"]`` holds the last observation before the reset (valid where
    done), and ``info`` may hold per-env tensors such as ``info["success"]`` (bool).
    ``first_member`` is the index of the env's member 0 in the whole population (non-zero when
    a population is split over several envs). ``action_layout`` names parts of the action,
    ``name -> (start, stop)`` (it may be empty); PPO reports the action noise of each part.
    """

    num_envs: int
    population: int
    first_member: int
    obs_dim: int
    action_dim: int
    obs_layout: dict[str, tuple[int, int]]
    action_layout: dict[str, tuple[int, int]]
    device: torch.device

    def reset(self, *, seed: int | None = None) -> torch.Tensor:
        """Resets every env; returns observations of shape ``(num_envs, obs_dim)``."""
        ...

    def step(
        self, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Steps every env; returns ``(obs, reward, terminated, truncated, info)``."""
        ...


@dataclasses.dataclass(frozen=True, kw_only=True)
class EnvSpec:
    """The sizes of a batched environment, enough to build a trainer without the env itself.

    Use it, e.g., to act with a saved policy; any :class:`VecEnv` has the same attributes.

    Attributes:
        obs_layout: Observation layout ``name -> (start, stop)``.
        obs_dim: Observation width.
        action_dim: Action width.
        population: Number of members P.
        num_envs: Number of envs, a multiple of P.
        device: Device of the env's tensors.
        first_member: Index of member 0 in the whole population.
        action_layout: Named parts of the action ``name -> (start, stop)``.
    """

    obs_layout: dict[str, tuple[int, int]]
    obs_dim: int
    action_dim: int
    population: int
    num_envs: int
    device: torch.device
    first_member: int = 0
    action_layout: dict[str, tuple[int, int]] = dataclasses.field(default_factory=dict)
