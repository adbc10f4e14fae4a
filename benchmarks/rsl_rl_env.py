"""The mentor task as an rsl_rl ``VecEnv``, so that rsl_rl's ``OnPolicyRunner`` trains on it.

Example::

    from rsl_rl.runners import OnPolicyRunner

    env = RslRlMentorEnv(MentorEnv(64, task=make_task("1"), device="cuda:0"), seed=0)
    runner = OnPolicyRunner(env, runner_config(PPOConfig()), log_dir=None, device="cuda:0")
    runner.learn(100)

The adapter presents one policy's envs, a :class:`~agile_newton.env.MentorEnv` with population 1.
Observations are the observation group ``"policy"`` (the 437 values of
:data:`~agile_newton.env.OBS_LAYOUT`), used by both actor and critic. Every step returns a fresh
copy (rsl_rl keeps the previous step's observations until it has stored the transition, while
the env overwrites its own in place). ``extras`` holds ``time_outs`` (truncated, not
terminated), ``final_obs`` (observations before the auto-reset) and ``log`` (the success rate of
the episodes that ended in the step, for rsl_rl's logger).
"""

from __future__ import annotations

import dataclasses
import math

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from agile_newton.env import MentorEnv
from agile_newton.learn import PPOConfig

__all__ = ["RslRlMentorEnv", "runner_config"]


class RslRlMentorEnv(VecEnv):
    """One policy's mentor envs behind rsl_rl's ``VecEnv`` interface (see module docstring)."""

    def __init__(self, env: MentorEnv, *, seed: int | None = None) -> None:
        """Wraps ``env`` and resets it.

        Args:
            env: The environment; its population must be 1.
            seed: Passed to ``env.reset``.
        """
        if env.population != 1:
            raise ValueError(f"the adapter presents one policy's envs; got a population of {env.population}")
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.action_dim
        self.max_episode_length = env.max_episode_steps
        self.device = env.device
        self.cfg = dataclasses.asdict(env.task)
        self._obs = self._wrap(env.reset(seed=seed))
        self._finished = torch.zeros((), device=self.device)
        self._return_sum = torch.zeros((), device=self.device)
        self._success_sum = torch.zeros((), device=self.device)

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """Policy steps of every env's current episode (the env's own counter)."""
        return self.env.episode_step

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_step.copy_(value)

    def _wrap(self, obs: torch.Tensor) -> TensorDict:
        return TensorDict({"policy": obs.clone()}, batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        """The current observations, group ``"policy"`` of shape ``(num_envs, 437)``."""
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Steps every env; done envs reset automatically.

        Args:
            actions: ``(num_envs, 15)``; the env clips them to [-1, 1].

        Returns:
            ``(observations, rewards, dones, extras)``: rewards ``(num_envs,)``, dones
            ``(num_envs,)`` as 0/1 integers, extras as in the module docstring.
        """
        obs, reward, terminated, truncated, info = self.env.step(actions)
        done = terminated | truncated
        self._obs = self._wrap(obs)
        self._finished += done.sum()
        self._return_sum += torch.where(done, info["episode_return"], 0.0).sum()
        self._success_sum += (info["success"] & done).sum()
        final_obs = TensorDict({"policy": info["final_obs"]}, batch_size=[self.num_envs], device=self.device)
        extras = {
            "time_outs": truncated,
            "final_obs": final_obs,
            "log": {"Episode/success_rate": info["success"][done].float()},
        }
        return self._obs, reward, done.long(), extras

    def episode_statistics(self) -> dict[str, float]:
        """Statistics of the episodes finished since the previous call (then cleared).

        Returns:
            ``count``, ``return_mean`` (undiscounted) and ``success_rate``; NaN where no
            episode finished.
        """
        count = float(self._finished)
        stats = {
            "count": count,
            "return_mean": float(self._return_sum) / count if count else math.nan,
            "success_rate": float(self._success_sum) / count if count else math.nan,
        }
        for total in (self._finished, self._return_sum, self._success_sum):
            total.zero_()
        return stats


def runner_config(ppo: PPOConfig, *, activation: str = "relu", save_interval: int = 50) -> dict:
    """An ``OnPolicyRunner`` configuration with the hyperparameters of our :class:`PPOConfig`.

    The actor is an MLP with ``ppo.policy_hidden_dims`` and a Gaussian with learned state-
    independent std (initially ``ppo.init_noise_std``); the critic an MLP with
    ``ppo.value_hidden_dims``. Both see the whole observation, normalised by running
    statistics when ``ppo.normalize_observations``. (Our actor-critic instead encodes the LiDAR
    and the proprioceptive inputs separately before its heads.)

    Args:
        ppo: Our PPO hyperparameters.
        activation: Hidden activation of both MLPs.
        save_interval: Iterations between the runner's checkpoints (when it has a log dir).

    Returns:
        The runner's ``train_cfg`` dictionary.
    """
    return {
        "num_steps_per_env": ppo.num_steps_per_env,
        "save_interval": save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {
            "class_name": "PPO",
            "num_learning_epochs": ppo.num_learning_epochs,
            "num_mini_batches": ppo.num_mini_batches,
            "clip_param": ppo.clip_param,
            "gamma": ppo.gamma,
            "lam": ppo.lam,
            "value_loss_coef": ppo.value_loss_coef,
            "use_clipped_value_loss": ppo.use_clipped_value_loss,
            "entropy_coef": ppo.entropy_coef,
            "learning_rate": ppo.learning_rate,
            "schedule": ppo.schedule,
            "desired_kl": ppo.desired_kl,
            "max_grad_norm": ppo.max_grad_norm,
        },
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(ppo.policy_hidden_dims),
            "activation": activation,
            "obs_normalization": ppo.normalize_observations,
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": ppo.init_noise_std},
        },
        "critic": {
            "class_name": "MLPModel",
            "hidden_dims": list(ppo.value_hidden_dims),
            "activation": activation,
            "obs_normalization": ppo.normalize_observations,
        },
    }
