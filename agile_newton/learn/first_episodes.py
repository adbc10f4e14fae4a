"""First-episode rollouts of a batched environment, shared by ARS training and policy evaluation.

Not PPO's rollout: PPO collects fixed-length rollouts across episode boundaries
(:func:`~agile_newton.learn.runner.ppo_rollout`); these run every env until its first episode ends.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import torch

from agile_newton.learn.vec_env import VecEnv

__all__ = ["EpisodeOutcome", "run_first_episodes"]


@dataclasses.dataclass(frozen=True)
class EpisodeOutcome:
    """Result of the first episode of every env, each field of shape ``(num_envs,)``.

    Attributes:
        returns: Undiscounted sum of rewards of the first episode (up to the horizon).
        lengths: Policy steps of the first episode (up to the horizon).
        finished: Whether the first episode ended (terminated or truncated) within the horizon.
        success: Whether ``info["success"]`` was true at the step that ended the first episode
            (all false when the env does not report success).
        cleared: Whether ``info["cleared_gap"]`` was true at the step that ended the first
            episode (all false when the env does not report it).
    """

    returns: torch.Tensor
    lengths: torch.Tensor
    finished: torch.Tensor
    success: torch.Tensor
    cleared: torch.Tensor

    def per_member(self, population: int) -> dict[str, torch.Tensor]:
        """Aggregates over each member's envs.

        Args:
            population: Number of members P.

        Returns:
            ``return_mean``, ``return_max``, ``length_mean``, ``success_rate`` and
            ``cleared_gap_rate``, each ``(P,)``.
        """
        returns = self.returns.view(population, -1)
        return {
            "return_mean": returns.mean(dim=1),
            "return_max": returns.amax(dim=1),
            "length_mean": self.lengths.view(population, -1).float().mean(dim=1),
            "success_rate": self.success.view(population, -1).float().mean(dim=1),
            "cleared_gap_rate": self.cleared.view(population, -1).float().mean(dim=1),
        }


@torch.no_grad()
def run_first_episodes(
    env: VecEnv,
    policy: Callable[[torch.Tensor], torch.Tensor],
    *,
    horizon: int,
    seed: int | None = None,
    observe: Callable[[torch.Tensor, torch.Tensor], None] | None = None,
    after_reset: Callable[[], None] | None = None,
    after_step: Callable[[dict[str, torch.Tensor], torch.Tensor, torch.Tensor], None] | None = None,
) -> EpisodeOutcome:
    """Resets the env and runs a policy until every env's first episode ends or ``horizon`` steps.

    What happens in an env after its first episode ends (auto-reset) is ignored.

    Args:
        env: Batched environment.
        policy: Maps observations ``(num_envs, obs_dim)`` to actions ``(num_envs, action_dim)``.
        horizon: Maximum number of policy steps.
        seed: Passed to ``env.reset``.
        observe: Optional callback ``observe(obs, alive)`` called before each action with the
            observations and a ``(num_envs,)`` bool mask of envs still in their first episode.
        after_reset: Optional callback called once after ``env.reset``, before the first step.
        after_step: Optional callback ``after_step(info, alive, done)`` called after each step
            with its ``info``, the mask of envs that were in their first episode during the step
            and the mask of envs whose episode the step ended.

    Returns:
        The first-episode outcome of every env.
    """
    obs = env.reset(seed=seed)
    if after_reset is not None:
        after_reset()
    returns = torch.zeros(env.num_envs, device=env.device)
    lengths = torch.zeros(env.num_envs, dtype=torch.long, device=env.device)
    alive = torch.ones(env.num_envs, dtype=torch.bool, device=env.device)
    success = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)
    cleared = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)
    for _ in range(horizon):
        if observe is not None:
            observe(obs, alive)
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        returns += torch.where(alive, reward, 0.0)
        lengths += alive
        done = terminated | truncated
        if after_step is not None:
            after_step(info, alive, done)
        if "success" in info:
            success |= info["success"] & alive & done
        if "cleared_gap" in info:
            cleared |= info["cleared_gap"] & alive & done
        alive &= ~done
        if not bool(alive.any()):
            break
    return EpisodeOutcome(returns=returns, lengths=lengths, finished=~alive, success=success, cleared=cleared)
