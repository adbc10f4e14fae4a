"""The runner: how a learner drives the batched env, in a training iteration and in an evaluation.

As in rsl_rl, the runner owns the env stepping and the algorithms only compute: the runner asks
an algorithm for actions, hands it the outcome of every step and calls its update. It needs of an
algorithm no more than the protocols below name, so :mod:`~agile_newton.learn.ppo` and
:mod:`~agile_newton.learn.ars` do not know it; :mod:`~agile_newton.learn.trainer` joins an
algorithm and these functions into a trainer.

* :class:`OnPolicyAlgorithm` (PPO): :func:`ppo_rollout` collects a fixed-length rollout across
  episode boundaries, :func:`ppo_iteration` follows it with the update;
* :class:`RandomSearchAlgorithm` (ARS): :func:`ars_iteration` runs the perturbed policies'
  first episodes, then the update;
* :class:`DeterministicPolicy` (either): :func:`evaluate` runs its first episodes.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Protocol

import torch

from agile_newton.learn.first_episodes import run_first_episodes
from agile_newton.learn.normalizer import RunningNormalizer
from agile_newton.learn.vec_env import VecEnv

__all__ = [
    "DeterministicPolicy",
    "OnPolicyAlgorithm",
    "OnPolicyConfig",
    "RandomSearchAlgorithm",
    "RandomSearchConfig",
    "ars_iteration",
    "evaluate",
    "ppo_iteration",
    "ppo_rollout",
]


class DeterministicPolicy(Protocol):
    """What :func:`evaluate` needs of a learner: P policies acting without noise."""

    population: int

    def act_deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions ``(E, action_dim)`` for observations ``(E, obs_dim)``, E a multiple of P."""
        ...


class OnPolicyConfig(Protocol):
    """The option of an on-policy algorithm the runner reads."""

    @property
    def num_steps_per_env(self) -> int:
        """Policy steps collected per env per iteration (rollout length T)."""
        ...


class OnPolicyAlgorithm(Protocol):
    """What :func:`ppo_rollout` and :func:`ppo_iteration` need of an on-policy algorithm."""

    population: int
    device: torch.device

    @property
    def config(self) -> OnPolicyConfig:
        """Its hyperparameters."""
        ...

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions ``(E, action_dim)`` of a training step for observations ``(E, obs_dim)``."""
        ...

    def process_step(
        self,
        rewards: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        info: Mapping[str, torch.Tensor],
    ) -> None:
        """Takes the outcome of the step whose actions :meth:`act` returned last."""
        ...

    def compute_returns(self, last_obs: torch.Tensor) -> None:
        """Completes the rollout with the observations ``(E, obs_dim)`` after its last step."""
        ...

    def update(self) -> dict[str, torch.Tensor]:
        """Learns from the completed rollout; returns per-member metrics ``(P,)``."""
        ...

    def episode_statistics(self) -> dict[str, torch.Tensor]:
        """Per-member ``(P,)`` statistics of the training episodes finished since the last call."""
        ...


class RandomSearchConfig(Protocol):
    """The option of a random-search algorithm the runner reads."""

    @property
    def horizon(self) -> int:
        """Maximum policy steps per rollout."""
        ...


class RandomSearchAlgorithm(Protocol):
    """What :func:`ars_iteration` needs of a random-search algorithm."""

    population: int
    obs_dim: int
    device: torch.device

    @property
    def config(self) -> RandomSearchConfig:
        """Its hyperparameters."""
        ...

    @property
    def num_envs(self) -> int:
        """Envs its rollouts run in."""
        ...

    def perturbations(self) -> tuple[torch.Tensor, torch.Tensor]:
        """This iteration's directions and the parameter sets ``(num_envs, num_params)`` they give."""
        ...

    def policy_actions(self, params: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """Actions ``(E, action_dim)`` of parameter sets, each driving consecutive envs."""
        ...

    def update(
        self, deltas: torch.Tensor, returns: torch.Tensor, visited: RunningNormalizer
    ) -> dict[str, torch.Tensor]:
        """Learns from the rollouts' returns ``(num_envs,)``; returns per-member metrics ``(P,)``."""
        ...


def ppo_rollout(algorithm: OnPolicyAlgorithm, env: VecEnv, obs: torch.Tensor) -> torch.Tensor:
    """Collects ``num_steps_per_env`` steps from ``env`` into ``algorithm`` and computes returns.

    Args:
        algorithm: The learner; ``env`` has its ``population * envs_per_member`` envs.
        env: Batched environment.
        obs: Current observations of shape ``(E, obs_dim)``.

    Returns:
        Observations after the rollout (pass them to the next call).
    """
    for _ in range(algorithm.config.num_steps_per_env):
        actions = algorithm.act(obs)
        obs, rewards, terminated, truncated, info = env.step(actions)
        algorithm.process_step(rewards, terminated, truncated, info)
    algorithm.compute_returns(obs)
    return obs


def ppo_iteration(
    algorithm: OnPolicyAlgorithm, env: VecEnv, obs: torch.Tensor
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """One rollout (:func:`ppo_rollout`) followed by one update.

    Args:
        algorithm: The learner.
        env: Batched environment.
        obs: Current observations of shape ``(E, obs_dim)``; the rollout continues the episodes
            under way.

    Returns:
        The observations after the rollout and per-member metrics ``(P,)``: those of
        :meth:`~agile_newton.learn.ppo.PPO.update`, those of
        :meth:`~agile_newton.learn.ppo.PPO.episode_statistics` (the training episodes that ended in
        the rollout) and ``update_s``, the update's wall time [s].
    """
    obs = ppo_rollout(algorithm, env, obs)
    start = time.perf_counter()
    metrics = algorithm.update()
    update_s = time.perf_counter() - start
    return obs, {
        **metrics,
        **algorithm.episode_statistics(),
        "update_s": torch.full((algorithm.population,), update_s, device=algorithm.device),
    }


@torch.no_grad()
def ars_iteration(
    algorithm: RandomSearchAlgorithm, env: VecEnv, *, seed: int | None = None
) -> dict[str, torch.Tensor]:
    """The 2N perturbed first episodes of every member (from ``env.reset(seed=seed)``), then the update.

    Args:
        algorithm: The learner.
        env: Batched environment with exactly ``algorithm.num_envs`` envs and
            ``algorithm.population`` members.
        seed: Passed to ``env.reset``.

    Returns:
        Per-member metrics of shape ``(P,)``: ``return_mean`` / ``return_max`` over the 2N perturbed
        rollouts, ``length_mean``, ``success_rate``, ``env_steps`` (policy steps taken inside first
        episodes), and those of :meth:`~agile_newton.learn.ars.ARS.update`.

    Raises:
        ValueError: ``env`` is not sized for ``algorithm``.
    """
    if env.num_envs != algorithm.num_envs or env.population != algorithm.population:
        raise ValueError(
            f"ARS needs {algorithm.num_envs} envs in {algorithm.population} member blocks, "
            f"env has {env.num_envs} in {env.population}"
        )
    p, obs_dim = algorithm.population, algorithm.obs_dim
    deltas, perturbed = algorithm.perturbations()
    visited = RunningNormalizer(p, obs_dim, device=algorithm.device)

    def observe(obs: torch.Tensor, alive: torch.Tensor) -> None:
        visited.update(obs.view(p, -1, obs_dim), alive.view(p, -1))

    outcome = run_first_episodes(
        env,
        lambda obs: algorithm.policy_actions(perturbed, obs),
        horizon=algorithm.config.horizon,
        observe=observe,
        seed=seed,
    )
    update = algorithm.update(deltas, outcome.returns, visited)
    metrics = outcome.per_member(p)
    metrics["env_steps"] = outcome.lengths.view(p, -1).sum(dim=1).float()
    return {**metrics, **update}


def evaluate(
    learner: DeterministicPolicy, env: VecEnv, *, horizon: int, seed: int | None = None
) -> dict[str, torch.Tensor]:
    """Runs the deterministic policies for one episode per env (resets ``env``).

    Args:
        learner: The policies; ``env.population`` equals its P (any number of envs per member).
        env: Batched environment.
        horizon: Maximum policy steps.
        seed: Passed to ``env.reset``.

    Returns:
        ``return_mean``, ``return_max``, ``length_mean``, ``success_rate`` and
        ``cleared_gap_rate``, each ``(P,)``.
    """
    outcome = run_first_episodes(env, learner.act_deterministic, horizon=horizon, seed=seed)
    return outcome.per_member(learner.population)
