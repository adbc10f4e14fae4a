"""The runners: how the learners drive the batched env, in a training iteration and in an evaluation.

As rsl_rl keeps its runners apart from its algorithms, :mod:`~agile_newton.learn.ppo` and
:mod:`~agile_newton.learn.ars` hold what a learner computes (actions, stored transitions, the
update) and these functions step the env for them; the learners' ``train_iteration`` and
``evaluate`` (:class:`~agile_newton.learn.trainer.Trainer`) call them.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import torch

from agile_newton.learn.first_episodes import run_first_episodes
from agile_newton.learn.normalizer import RunningNormalizer
from agile_newton.learn.vec_env import VecEnv

if TYPE_CHECKING:
    from agile_newton.learn.ars import ARS
    from agile_newton.learn.ppo import PPO
    from agile_newton.learn.trainer import Trainer

__all__ = ["ars_iteration", "evaluate", "ppo_iteration", "ppo_rollout"]


def ppo_rollout(ppo: PPO, env: VecEnv, obs: torch.Tensor) -> torch.Tensor:
    """Collects ``num_steps_per_env`` steps from ``env`` into ``ppo``'s storage and computes returns.

    Args:
        ppo: The learner; ``env`` has its ``population * envs_per_member`` envs.
        env: Batched environment.
        obs: Current observations of shape ``(E, obs_dim)``.

    Returns:
        Observations after the rollout (pass them to the next call).
    """
    for _ in range(ppo.config.num_steps_per_env):
        actions = ppo.act(obs)
        obs, rewards, terminated, truncated, info = env.step(actions)
        ppo.process_step(rewards, terminated, truncated, info)
    ppo.compute_returns(obs)
    return obs


def ppo_iteration(ppo: PPO, env: VecEnv, obs: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """One rollout (:func:`ppo_rollout`) followed by one update.

    Args:
        ppo: The learner.
        env: Batched environment.
        obs: Current observations of shape ``(E, obs_dim)``; the rollout continues the episodes
            under way.

    Returns:
        The observations after the rollout and per-member metrics ``(P,)``: those of
        :meth:`~agile_newton.learn.ppo.PPO.update`, those of
        :meth:`~agile_newton.learn.ppo.PPO.episode_statistics` (the training episodes that ended in
        the rollout) and ``update_s``, the update's wall time [s].
    """
    obs = ppo_rollout(ppo, env, obs)
    start = time.perf_counter()
    metrics = ppo.update()
    update_s = time.perf_counter() - start
    return obs, {
        **metrics,
        **ppo.episode_statistics(),
        "update_s": torch.full((ppo.population,), update_s, device=ppo.device),
    }


@torch.no_grad()
def ars_iteration(ars: ARS, env: VecEnv, *, seed: int | None = None) -> dict[str, torch.Tensor]:
    """The 2N perturbed first episodes of every member (from ``env.reset(seed=seed)``), then the update.

    Args:
        ars: The learner.
        env: Batched environment with exactly ``ars.num_envs`` envs and ``ars.population`` members.
        seed: Passed to ``env.reset``.

    Returns:
        Per-member metrics of shape ``(P,)``: ``return_mean`` / ``return_max`` over the 2N perturbed
        rollouts, ``length_mean``, ``success_rate``, ``env_steps`` (policy steps taken inside first
        episodes), and those of :meth:`~agile_newton.learn.ars.ARS.update`.

    Raises:
        ValueError: ``env`` is not sized for ``ars``.
    """
    if env.num_envs != ars.num_envs or env.population != ars.population:
        raise ValueError(
            f"ARS needs {ars.num_envs} envs in {ars.population} member blocks, "
            f"env has {env.num_envs} in {env.population}"
        )
    p, obs_dim = ars.population, ars.obs_dim
    deltas, perturbed = ars.perturbations()
    visited = RunningNormalizer(p, obs_dim, device=ars.device)

    def observe(obs: torch.Tensor, alive: torch.Tensor) -> None:
        visited.update(obs.view(p, -1, obs_dim), alive.view(p, -1))

    outcome = run_first_episodes(
        env,
        lambda obs: ars.policy_actions(perturbed, obs),
        horizon=ars.config.horizon,
        observe=observe,
        seed=seed,
    )
    update = ars.update(deltas, outcome.returns, visited)
    metrics = outcome.per_member(p)
    metrics["env_steps"] = outcome.lengths.view(p, -1).sum(dim=1).float()
    return {**metrics, **update}


def evaluate(
    trainer: Trainer, env: VecEnv, *, horizon: int, seed: int | None = None
) -> dict[str, torch.Tensor]:
    """Runs the deterministic policies for one episode per env (resets ``env``).

    Args:
        trainer: The learner; ``env.population`` equals its P (any number of envs per member).
        env: Batched environment.
        horizon: Maximum policy steps.
        seed: Passed to ``env.reset``.

    Returns:
        ``return_mean``, ``return_max``, ``length_mean``, ``success_rate``, each ``(P,)``.
    """
    outcome = run_first_episodes(env, trainer.act_deterministic, horizon=horizon, seed=seed)
    return outcome.per_member(trainer.population)
