"""Imitation of demonstrations by a PPO actor-critic: the policy's mean by regression, the critic on returns.

A demonstration is a set of (observation, action, return) samples recorded from a teacher (for
example an open-loop leap program, executed with injected action noise so that the samples cover
the states the student will drift into: DART). :func:`fit_demonstrations` fits a one-member
:class:`~agile_newton.learn.ppo.PPO` to them: its observation normaliser takes the samples'
statistics, the actor's mean regresses on the teacher's actions (mean squared error) and the
critic on the samples' discounted returns, both with Adam over shuffled minibatches. The action
std stays at its initial value, so PPO can start from the fitted policy and go on exploring.
"""

from __future__ import annotations

import dataclasses

import torch

from agile_newton.errors import OptionError
from agile_newton.learn.ppo import PPO


@dataclasses.dataclass(frozen=True, kw_only=True)
class ImitationConfig:
    """Settings of :func:`fit_demonstrations`."""

    epochs: int = 30
    """Passes over the demonstrations."""
    batch_size: int = 4096
    """Samples per minibatch."""
    learning_rate: float = 1e-3
    """Adam's step size."""
    value_coef: float = 0.1
    """Weight of the critic's squared error against the actor's in the loss."""

    def validate(self) -> None:
        """Raise :class:`~agile_newton.errors.OptionError` for settings that cannot work."""
        for name in ("epochs", "batch_size", "learning_rate", "value_coef"):
            value = getattr(self, name)
            if not value > 0:
                raise OptionError(f"--imitation.{name.replace('_', '-')} must be positive, got {value}")


def discounted_returns(
    rewards: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor, *, gamma: float
) -> torch.Tensor:
    """Discounted return of every step of recorded episodes, ``(T, E)``.

    An episode's return restarts after the step that ended it; a truncated episode (and the
    unfinished one at the end of the recording) is not bootstrapped, so its last returns are low.

    Args:
        rewards: Rewards, ``(T, E)``.
        terminated: Whether each step ended its episode in a terminal state, ``(T, E)`` bool.
        truncated: Whether each step ended its episode at the time limit, ``(T, E)`` bool.
        gamma: Discount factor.
    """
    returns = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * running * ~(terminated[t] | truncated[t])
        returns[t] = running
    return returns


def fit_demonstrations(
    trainer: PPO,
    obs: torch.Tensor,
    actions: torch.Tensor,
    returns: torch.Tensor,
    *,
    config: ImitationConfig = ImitationConfig(),
    seed: int = 0,
) -> dict[str, float]:
    """Fit a one-member PPO trainer's normaliser, actor mean and critic to demonstrations.

    Args:
        trainer: A PPO trainer of one member; its parameters and normaliser are overwritten.
        obs: Raw (unnormalised) observations, ``(N, obs_dim)``.
        actions: The teacher's actions, ``(N, action_dim)`` (clipped to [-1, 1] here).
        returns: Discounted returns, ``(N,)``.
        config: Fitting settings.
        seed: Seed of the minibatch order.

    Returns:
        ``action_mse`` and ``value_mse`` over the last epoch, and ``samples``.
    """
    if trainer.population != 1:
        raise ValueError(f"fit_demonstrations fits one member, the trainer has {trainer.population}")
    n = obs.shape[0]
    if not (actions.shape[0] == returns.shape[0] == n) or n == 0:
        raise ValueError(f"demonstrations need as many actions and returns as observations, got {n}")
    device = trainer.device
    obs, actions, returns = obs.to(device), actions.to(device).clamp(-1.0, 1.0), returns.to(device)
    normalizer = trainer.normalizer
    normalizer.mean.zero_()
    normalizer.var.fill_(1.0)
    normalizer.count.zero_()
    normalizer.update(obs[None])
    ac = trainer.actor_critic
    std = ac.log_std.detach().clone()
    params = [p for name, p in ac.named_parameters() if name != "log_std"]
    optimizer = torch.optim.Adam(params, lr=config.learning_rate)
    generator = torch.Generator(device="cpu").manual_seed(seed)
    action_loss = value_loss = torch.zeros(())
    for _ in range(config.epochs):
        order = torch.randperm(n, generator=generator).to(device)
        action_sum, value_sum = 0.0, 0.0
        for start in range(0, n, config.batch_size):
            index = order[start : start + config.batch_size]
            x = normalizer(obs[index][None])
            action_loss = (ac.action_mean(x)[0] - actions[index]).square().mean()
            value_loss = (ac.value(x)[0] - returns[index]).square().mean()
            optimizer.zero_grad(set_to_none=True)
            (action_loss + config.value_coef * value_loss).backward()
            optimizer.step()
            action_sum += float(action_loss.detach()) * len(index)
            value_sum += float(value_loss.detach()) * len(index)
    with torch.no_grad():
        ac.log_std.copy_(std)
    return {"action_mse": action_sum / n, "value_mse": value_sum / n, "samples": int(n)}
