"""Proximal Policy Optimization for a population of independent policies trained in one batch.

P members share one batched environment: member ``p`` owns envs
``[p * envs_per_member, (p + 1) * envs_per_member)`` and learns only from them. All members'
networks are stacked (:class:`~agile_newton.learn.networks.PopulationActorCritic`), so acting and learning are
batched over the population. Nothing couples members:

* the loss is the sum over members of each member's own mean loss, so a member's gradient depends
  only on its own data;
* gradients are clipped by each member's own norm (:func:`clip_grad_norm_per_member_`);
* observations, advantages and minibatch shuffling are per member;
* :class:`PopulationAdam` is elementwise and keeps a learning rate per member, which the adaptive
  KL schedule adjusts from that member's KL divergence alone.

The algorithm steps no env; its driver (the runner) does, one iteration being::

    for _ in range(ppo.config.num_steps_per_env):
        obs, rewards, terminated, truncated, info = env.step(ppo.act(obs))
        ppo.process_step(rewards, terminated, truncated, info)
    ppo.compute_returns(obs)
    metrics = ppo.update()   # losses; ppo.episode_statistics() gives the finished episodes' returns
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import torch
from torch import nn

from agile_newton.errors import OptionError
from agile_newton.learn.networks import PopulationActorCritic, load_member_state_dict, member_state_dict
from agile_newton.learn.normalizer import RunningNormalizer
from agile_newton.learn.optimizer import PopulationAdam, clip_grad_norm_per_member_
from agile_newton.learn.options import (
    NON_NEGATIVE,
    POSITIVE,
    POSITIVE_EACH,
    POSITIVE_INT,
    UNIT,
    WIDTHS,
    check_fields,
    flag,
)
from agile_newton.learn.storage import RolloutStorage
from agile_newton.learn.vec_env import VecEnv
from agile_newton.seeding import MemberStreams

__all__ = ["PPO", "PPOConfig"]


@dataclasses.dataclass(kw_only=True)
class PPOConfig:
    """PPO hyperparameters (defaults follow rsl_rl / legged_gym unless noted).

    Attributes:
        num_steps_per_env: Policy steps collected per env per iteration (rollout length T).
        num_learning_epochs: Passes over each rollout.
        num_mini_batches: Minibatches per pass; each member's T * envs_per_member samples are
            split into this many parts.
        clip_param: PPO ratio clip epsilon (also the value clip range).
        gamma: Discount factor per policy step.
        lam: GAE lambda.
        value_loss_coef: Weight of the value loss.
        use_clipped_value_loss: Clip the value prediction around its rollout value.
        entropy_coef: Weight of the entropy bonus.
        learning_rate: Initial Adam learning rate of every member.
        schedule: ``"adaptive"`` adapts each member's learning rate from its own KL divergence
            (divide by 1.5 when KL > 2 * desired_kl, multiply by 1.5 when KL < desired_kl / 2);
            ``"fixed"`` keeps ``learning_rate``.
        desired_kl: Target KL divergence per minibatch for the adaptive schedule.
        min_learning_rate: Lower bound of the adaptive learning rate.
        max_learning_rate: Upper bound of the adaptive learning rate.
        max_grad_norm: Bound on each member's own gradient norm.
        normalize_advantage: Standardise advantages per member over the whole rollout.
        normalize_observations: Normalise observations with per-member running statistics.
        observation_clip: Clip of the normalised observations.
        init_noise_std: Initial action standard deviation (actions are in [-1, 1] env units): one
            value for every action, or one per action (in the env's action order).
        lidar_hidden_dims: LiDAR encoder widths (paper: (32, 16, 4)).
        proprio_hidden_dims: Proprioceptive encoder widths (not given in the paper; chosen).
        policy_hidden_dims: Policy head widths (paper: (256, 128)).
        value_hidden_dims: Value head widths (paper: (512, 256)).
        policy_output_gain: Orthogonal gain of the policy head's last layer at initialisation
            (0.01, rsl_rl's). 0 starts every action mean at exactly 0, so that a fresh policy runs
            the PMTG's gait program, or its leap program, unchanged: a residual that starts at zero.
    """

    num_steps_per_env: int = 24
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    value_loss_coef: float = 1.0
    use_clipped_value_loss: bool = True
    entropy_coef: float = 0.005
    learning_rate: float = 1e-3
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    desired_kl: float = 0.01
    min_learning_rate: float = 1e-5
    max_learning_rate: float = 1e-2
    max_grad_norm: float = 1.0
    normalize_advantage: bool = True
    normalize_observations: bool = True
    observation_clip: float = 10.0
    init_noise_std: float | tuple[float, ...] = 0.5
    lidar_hidden_dims: tuple[int, ...] = (32, 16, 4)
    proprio_hidden_dims: tuple[int, ...] = (128, 64)
    policy_hidden_dims: tuple[int, ...] = (256, 128)
    value_hidden_dims: tuple[int, ...] = (512, 256)
    policy_output_gain: float = dataclasses.field(default=0.01, metadata={"added": True})

    def validate(self, prefix: str = "--ppo.") -> None:
        """Raise :class:`~agile_newton.errors.OptionError` for a value that cannot work.

        The error names the option: ``prefix`` followed by the field's name.
        """
        check_fields(self, _PPO_RULES, prefix)
        if self.min_learning_rate > self.max_learning_rate:
            raise OptionError(
                f"{flag(prefix, 'min_learning_rate')} {self.min_learning_rate:g} is above "
                f"{flag(prefix, 'max_learning_rate')} {self.max_learning_rate:g}"
            )

    def validate_for_env(self, *, envs_per_member: int, action_dim: int, prefix: str = "--ppo.") -> None:
        """Raise :class:`~agile_newton.errors.OptionError` for options that do not fit the env.

        That is when a member's rollout of ``num_steps_per_env x envs_per_member`` samples cannot
        fill ``num_mini_batches`` minibatches, or ``init_noise_std`` has neither one value nor
        ``action_dim``.
        """
        stds = self.init_noise_std
        if isinstance(stds, tuple) and len(stds) not in (1, action_dim):
            raise OptionError(
                f"{flag(prefix, 'init_noise_std')} takes one value or one per action ({action_dim}), "
                f"got {len(stds)}"
            )
        samples = self.num_steps_per_env * envs_per_member
        if self.num_mini_batches > samples:
            raise OptionError(
                f"{flag(prefix, 'num_mini_batches')} {self.num_mini_batches} is more than the {samples} "
                f"samples per member and iteration ({flag(prefix, 'num_steps_per_env')} x envs per member)"
            )


_PPO_RULES = {
    "num_steps_per_env": POSITIVE_INT,
    "num_learning_epochs": POSITIVE_INT,
    "num_mini_batches": POSITIVE_INT,
    "clip_param": POSITIVE,
    "gamma": UNIT,
    "lam": UNIT,
    "value_loss_coef": NON_NEGATIVE,
    "entropy_coef": NON_NEGATIVE,
    "learning_rate": POSITIVE,
    "schedule": ("adaptive or fixed", lambda v: v in ("adaptive", "fixed")),
    "desired_kl": POSITIVE,
    "min_learning_rate": POSITIVE,
    "max_learning_rate": POSITIVE,
    "max_grad_norm": POSITIVE,
    "observation_clip": POSITIVE,
    "init_noise_std": POSITIVE_EACH,
    "lidar_hidden_dims": WIDTHS,
    "proprio_hidden_dims": WIDTHS,
    "policy_hidden_dims": WIDTHS,
    "value_hidden_dims": WIDTHS,
    "policy_output_gain": NON_NEGATIVE,
}


def _gather_samples(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Selects samples ``index`` (shape ``(P, B)``) from ``x`` (shape ``(P, N, ...)``) per member."""
    index = index.view(*index.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:])
    return x.gather(1, index)


class PPO:
    """PPO of P independent Gaussian actor-critics (see module docstring)."""

    def __init__(
        self,
        obs_layout: Mapping[str, tuple[int, int]],
        obs_dim: int,
        action_dim: int,
        population: int,
        envs_per_member: int,
        *,
        config: PPOConfig,
        device: torch.device | str,
        seed: int,
        first_member: int = 0,
        action_layout: Mapping[str, tuple[int, int]] | None = None,
    ) -> None:
        """Creates networks, normaliser, optimiser and rollout storage.

        Args:
            obs_layout: Observation layout ``name -> (start, stop)``; must contain ``"lidar"``.
            obs_dim: Observation width.
            action_dim: Action width.
            population: Number of members P.
            envs_per_member: Envs per member; the env has ``population * envs_per_member`` envs.
            config: Hyperparameters.
            device: Device of all tensors.
            seed: Seed of the run; each member's initialisation, action noise and minibatch order
                come from streams of its own (:class:`~agile_newton.seeding.MemberStreams`).
            first_member: Index of this trainer's first member in the whole population, so that a
                population split over several trainers draws what it would draw in one.
            action_layout: Named parts of the action ``name -> (start, stop)``; :meth:`update`
                reports each part's mean action std as ``action_std_<name>``.
        """
        members = range(first_member, first_member + population)
        self.config = config
        self.action_layout = dict(action_layout or {})
        self.device = torch.device(device)
        self.population = population
        self.envs_per_member = envs_per_member
        self.num_envs = population * envs_per_member
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.actor_critic = PopulationActorCritic(
            obs_layout,
            obs_dim,
            action_dim,
            population,
            lidar_hidden_dims=config.lidar_hidden_dims,
            proprio_hidden_dims=config.proprio_hidden_dims,
            policy_hidden_dims=config.policy_hidden_dims,
            value_hidden_dims=config.value_hidden_dims,
            init_noise_std=config.init_noise_std,
            policy_output_gain=config.policy_output_gain,
            streams=MemberStreams(seed, members, purpose="ppo init", device="cpu"),
            device=self.device,
        )
        self.normalizer = RunningNormalizer(
            population, obs_dim, clip=config.observation_clip, device=self.device
        )
        self.optimizer = PopulationAdam(
            list(self.actor_critic.parameters()),
            torch.full((population,), config.learning_rate, device=self.device),
        )
        self.storage = RolloutStorage(
            config.num_steps_per_env, self.num_envs, obs_dim, action_dim, device=self.device
        )
        self.streams = MemberStreams(seed, members, purpose="ppo", device=self.device)
        """Per-member streams of the action noise and the minibatch order."""
        self.last_update: dict[str, torch.Tensor] | None = None
        """The metrics :meth:`update` returned last (``None`` before the first update)."""
        self._episode_return = torch.zeros(self.num_envs, device=self.device)
        self._episode_length = torch.zeros(self.num_envs, device=self.device)
        self._reset_episode_statistics()

    @classmethod
    def for_env(cls, env: VecEnv, *, config: PPOConfig, seed: int) -> PPO:
        """Creates a trainer sized for ``env`` (its layout, widths, population and device)."""
        return cls(
            env.obs_layout,
            env.obs_dim,
            env.action_dim,
            env.population,
            env.num_envs // env.population,
            config=config,
            device=env.device,
            seed=seed,
            first_member=env.first_member,
            action_layout=env.action_layout,
        )

    @property
    def learning_rate(self) -> torch.Tensor:
        """Current learning rate of every member, shape ``(P,)``."""
        return self.optimizer.lr.clone()

    def _normalize(self, obs: torch.Tensor, *, update: bool) -> torch.Tensor:
        """Reshapes ``(E, obs_dim)`` to ``(P, E / P, obs_dim)`` and normalises per member."""
        obs = obs.view(self.population, -1, self.obs_dim)
        if not self.config.normalize_observations:
            return obs
        if update:
            self.normalizer.update(obs)
        return self.normalizer(obs)

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Samples actions for a training step and records them in the rollout storage.

        Updates the observation statistics with ``obs`` first.

        Args:
            obs: Observations of shape ``(E, obs_dim)``.

        Returns:
            Unbounded Gaussian actions of shape ``(E, action_dim)``.
        """
        storage = self.storage
        if storage.step >= storage.num_steps:
            raise RuntimeError("rollout storage is full; call update() before acting again")
        obs_n = self._normalize(obs, update=True)
        mean = self.actor_critic.action_mean(obs_n)
        std = self.actor_critic.action_std.unsqueeze(1).expand_as(mean)
        noise = self.streams.randn(*mean.shape[1:])
        actions = mean + std * noise
        log_prob = (-0.5 * noise.square() - std.log() - 0.5 * math.log(2.0 * math.pi)).sum(-1)
        t = storage.step
        storage.observations[t] = obs_n.reshape(self.num_envs, -1)
        storage.actions[t] = actions.reshape(self.num_envs, -1)
        storage.action_mean[t] = mean.reshape(self.num_envs, -1)
        storage.action_std[t] = std.reshape(self.num_envs, -1)
        storage.log_probs[t] = log_prob.reshape(-1)
        storage.values[t] = self.actor_critic.value(obs_n).reshape(-1)
        return storage.actions[t].clone()

    @torch.no_grad()
    def act_deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """Action means for evaluation; touches neither statistics nor storage.

        Args:
            obs: Observations of shape ``(E, obs_dim)``, E a multiple of P.

        Returns:
            Actions of shape ``(E, action_dim)``.
        """
        return self.actor_critic.action_mean(self._normalize(obs, update=False)).reshape(obs.shape[0], -1)

    @torch.no_grad()
    def process_step(
        self,
        rewards: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        info: Mapping[str, torch.Tensor],
    ) -> None:
        """Records the outcome of the step whose actions :meth:`act` returned last.

        On truncation (and not termination) the reward is bootstrapped with
        ``gamma * V(info["final_obs"])``; on termination it is not.

        Args:
            rewards: Rewards of shape ``(E,)``.
            terminated: ``(E,)`` bool, episode ended in a terminal state.
            truncated: ``(E,)`` bool, episode cut off (time limit).
            info: Env info; needs ``"final_obs"`` when any env is truncated, may hold
                ``"success"`` (``(E,)`` bool) for the episode statistics.
        """
        storage = self.storage
        t = storage.step
        done = terminated | truncated
        bootstrap = truncated & ~terminated
        stored = rewards.float()
        if bool(bootstrap.any()):
            final_obs = self._normalize(info["final_obs"], update=False)
            final_values = self.actor_critic.value(final_obs).reshape(-1)
            stored = stored + self.config.gamma * torch.where(bootstrap, final_values, 0.0)
        storage.rewards[t] = stored
        storage.dones[t] = done
        storage.step += 1
        self._track_episodes(rewards.float(), done, info.get("success"))

    @torch.no_grad()
    def compute_returns(self, last_obs: torch.Tensor) -> None:
        """Computes GAE advantages and returns of the full rollout.

        Args:
            last_obs: Observations after the last step, shape ``(E, obs_dim)``.
        """
        if self.storage.step != self.storage.num_steps:
            raise RuntimeError(f"rollout holds {self.storage.step} of {self.storage.num_steps} steps")
        last_values = self.actor_critic.value(self._normalize(last_obs, update=False)).reshape(-1)
        self.storage.compute_returns(last_values, gamma=self.config.gamma, lam=self.config.lam)

    def _by_member(self, x: torch.Tensor) -> torch.Tensor:
        """``(T, E, ...)`` -> ``(P, T * E / P, ...)``."""
        t = x.shape[0]
        x = x.view(t, self.population, self.envs_per_member, *x.shape[2:]).transpose(0, 1)
        return x.reshape(self.population, t * self.envs_per_member, *x.shape[3:])

    def update(self) -> dict[str, torch.Tensor]:
        """Runs the PPO epochs on the stored rollout (after :meth:`compute_returns`) and clears it.

        Returns:
            Per-member metrics, each of shape ``(P,)``, averaged over minibatches:
            ``surrogate_loss``, ``value_loss``, ``entropy``, ``kl`` (behaviour to current policy),
            ``clip_fraction``, ``grad_norm`` (before clipping), and after the update
            ``learning_rate``, ``action_std`` (mean over action dimensions) and
            ``action_std_<name>`` (mean over the part ``name`` of ``action_layout``).
        """
        cfg = self.config
        s = self.storage
        data = {
            "obs": s.observations,
            "actions": s.actions,
            "old_mean": s.action_mean,
            "old_std": s.action_std,
            "old_log_prob": s.log_probs,
            "old_values": s.values,
            "returns": s.returns,
            "advantages": s.advantages,
        }
        data = {key: self._by_member(value) for key, value in data.items()}
        if cfg.normalize_advantage:
            adv = data["advantages"]
            data["advantages"] = (adv - adv.mean(dim=1, keepdim=True)) / (adv.std(dim=1, keepdim=True) + 1e-8)
        num_samples = data["obs"].shape[1]
        totals: dict[str, torch.Tensor] = {}
        num_updates = 0
        for _ in range(cfg.num_learning_epochs):
            order = self.streams.rand(num_samples).argsort(dim=1)
            for idx in order.tensor_split(cfg.num_mini_batches, dim=1):
                metrics = self._learn_minibatch(
                    {key: _gather_samples(value, idx) for key, value in data.items()}
                )
                for key, value in metrics.items():
                    totals[key] = totals.get(key, 0.0) + value
                num_updates += 1
        self.optimizer.zero_grad()
        s.step = 0
        result = {key: value / num_updates for key, value in totals.items()}
        result["learning_rate"] = self.learning_rate
        std = self.actor_critic.action_std.detach()
        result["action_std"] = std.mean(dim=1)
        for name, (start, stop) in self.action_layout.items():
            result[f"action_std_{name}"] = std[:, start:stop].mean(dim=1)
        self.last_update = result
        return result

    def _learn_minibatch(self, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One gradient step on a minibatch of shape ``(P, B, ...)``; returns per-member metrics."""
        cfg = self.config
        dist = self.actor_critic.distribution(batch["obs"])
        log_prob = dist.log_prob(batch["actions"]).sum(-1)
        entropy = dist.entropy().sum(-1).mean(dim=1)
        values = self.actor_critic.value(batch["obs"])

        with torch.no_grad():
            old_mean, old_std = batch["old_mean"], batch["old_std"]
            kl = (
                (
                    torch.log(dist.stddev / old_std)
                    + (old_std.square() + (old_mean - dist.mean).square()) / (2.0 * dist.variance)
                    - 0.5
                )
                .sum(-1)
                .mean(dim=1)
            )
            if cfg.schedule == "adaptive":
                lr = self.optimizer.lr
                lr = torch.where(kl > 2.0 * cfg.desired_kl, lr / 1.5, lr)
                lr = torch.where(kl < 0.5 * cfg.desired_kl, lr * 1.5, lr)
                self.optimizer.lr = lr.clamp(cfg.min_learning_rate, cfg.max_learning_rate)

        advantages = batch["advantages"]
        ratio = torch.exp(log_prob - batch["old_log_prob"])
        surrogate = torch.maximum(
            -advantages * ratio, -advantages * ratio.clamp(1.0 - cfg.clip_param, 1.0 + cfg.clip_param)
        ).mean(dim=1)
        returns = batch["returns"]
        if cfg.use_clipped_value_loss:
            old_values = batch["old_values"]
            clipped = old_values + (values - old_values).clamp(-cfg.clip_param, cfg.clip_param)
            value_loss = torch.maximum((values - returns).square(), (clipped - returns).square()).mean(dim=1)
        else:
            value_loss = (values - returns).square().mean(dim=1)
        loss = surrogate + cfg.value_loss_coef * value_loss - cfg.entropy_coef * entropy

        self.optimizer.zero_grad()
        loss.sum().backward()
        grad_norm = clip_grad_norm_per_member_(self.optimizer.params, cfg.max_grad_norm)
        self.optimizer.step()
        return {
            "surrogate_loss": surrogate.detach(),
            "value_loss": value_loss.detach(),
            "entropy": entropy.detach(),
            "kl": kl,
            "clip_fraction": ((ratio.detach() - 1.0).abs() > cfg.clip_param).float().mean(dim=1),
            "grad_norm": grad_norm,
        }

    def nonfinite_loss(self) -> torch.Tensor:
        """``(P,)`` bool: whether each member's surrogate or value loss of the last update was non-finite.

        Non-finite is a NaN or an infinity; all false before the first update.
        """
        last = self.last_update
        if last is None:
            return torch.zeros(self.population, dtype=torch.bool, device=self.device)
        return ~(torch.isfinite(last["surrogate_loss"]) & torch.isfinite(last["value_loss"]))

    def inference_policy(self) -> nn.Module:
        """The deterministic policy (the Gaussian mean) of a one-member trainer as a module.

        It maps raw observations ``(B, obs_dim)`` to actions ``(B, action_dim)``, normalisation
        included.
        """
        return _InferencePolicy(self)

    def _reset_episode_statistics(self) -> None:
        zeros = torch.zeros(self.population, device=self.device)
        self._finished_count = zeros.clone()
        self._finished_return_sum = zeros.clone()
        self._finished_return_max = torch.full_like(zeros, -math.inf)
        self._finished_length_sum = zeros.clone()
        self._finished_success = zeros.clone()

    def _track_episodes(
        self, rewards: torch.Tensor, done: torch.Tensor, success: torch.Tensor | None
    ) -> None:
        self._episode_return += rewards
        self._episode_length += 1.0
        finished = done.view(self.population, -1)
        weight = finished.float()
        returns = self._episode_return.view(self.population, -1)
        self._finished_count += weight.sum(dim=1)
        self._finished_return_sum += (weight * returns).sum(dim=1)
        self._finished_return_max = torch.maximum(
            self._finished_return_max, torch.where(finished, returns, -math.inf).amax(dim=1)
        )
        self._finished_length_sum += (weight * self._episode_length.view(self.population, -1)).sum(dim=1)
        if success is not None:
            self._finished_success += (weight * success.view(self.population, -1).float()).sum(dim=1)
        self._episode_return.masked_fill_(done, 0.0)
        self._episode_length.masked_fill_(done, 0.0)

    def episode_statistics(self) -> dict[str, torch.Tensor]:
        """Statistics of the training episodes finished since the previous call (then cleared).

        Returns:
            Per-member tensors of shape ``(P,)``: ``count`` (episodes finished), ``return_mean``
            and ``return_max`` (undiscounted returns), ``length_mean`` (policy steps) and
            ``success_rate`` (fraction with ``info["success"]`` true at their last step); NaN
            where a member finished no episode.
        """
        count = self._finished_count
        safe = count.clamp(min=1.0)
        none = count == 0
        stats = {
            "count": count.clone(),
            "return_mean": torch.where(none, math.nan, self._finished_return_sum / safe),
            "return_max": torch.where(none, math.nan, self._finished_return_max),
            "length_mean": torch.where(none, math.nan, self._finished_length_sum / safe),
            "success_rate": torch.where(none, math.nan, self._finished_success / safe),
        }
        self._reset_episode_statistics()
        return stats

    def state_dict(self) -> dict[str, Any]:
        """Full trainer state (networks, normaliser, optimiser, random streams), member-first."""
        return {
            "actor_critic": self.actor_critic.state_dict(),
            "normalizer": self.normalizer.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "streams": self.streams.get_state(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restores a state returned by :meth:`state_dict` (same population and sizes)."""
        self.actor_critic.load_state_dict(state["actor_critic"])
        self.normalizer.load_state_dict(state["normalizer"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.streams.set_state(state["streams"])

    def member_state_dict(self, index: int) -> dict[str, dict[str, torch.Tensor]]:
        """One member's policy, value function and observation statistics (no population axis).

        Args:
            index: Member index.

        Returns:
            ``{"actor_critic": ..., "normalizer": ...}``, loadable into any trainer with the same
            network sizes via :meth:`load_member_state_dict`.
        """
        return {
            "actor_critic": member_state_dict(self.actor_critic, index),
            "normalizer": member_state_dict(self.normalizer, index),
        }

    def load_member_state_dict(
        self,
        state: Mapping[str, Mapping[str, torch.Tensor]],
        members: Sequence[int] | torch.Tensor | None = None,
    ) -> None:
        """Copies one member's state into some (default: all) members, e.g. to warm-start.

        The overwritten members' Adam moments are cleared and their learning rate is reset to
        ``config.learning_rate``.

        Args:
            state: Output of :meth:`member_state_dict`.
            members: Members to overwrite; ``None`` overwrites every member.
        """
        load_member_state_dict(self.actor_critic, state["actor_critic"], members)
        load_member_state_dict(self.normalizer, state["normalizer"], members)
        index = torch.arange(self.population, device=self.device) if members is None else members
        self.optimizer.reset_members(
            torch.as_tensor(index, dtype=torch.long, device=self.device), self.config.learning_rate
        )


class _InferencePolicy(nn.Module):
    """One member's Gaussian mean of :meth:`PPO.inference_policy`."""

    def __init__(self, ppo: PPO):
        super().__init__()
        self.normalize = ppo.config.normalize_observations
        self.normalizer = ppo.normalizer
        self.actor_critic = ppo.actor_critic

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.unsqueeze(0)
        if self.normalize:
            x = self.normalizer(x)
        return self.actor_critic.action_mean(x).squeeze(0)
