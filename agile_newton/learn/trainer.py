"""What every learner offers its callers (:class:`Trainer`), the trainers, and the learners by name.

A trainer joins an algorithm and the runner: :class:`PPOTrainer` is the
:class:`~agile_newton.learn.ppo.PPO` algorithm whose iterations and evaluations the runner
(:mod:`~agile_newton.learn.runner`) drives, :class:`ARSTrainer` the same for
:class:`~agile_newton.learn.ars.ARS`. :func:`make_trainer` is the one place that maps an
algorithm's name to its config and trainer classes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal, Protocol

import torch

from agile_newton.learn.ars import ARS, ARSConfig
from agile_newton.learn.normalizer import RunningNormalizer
from agile_newton.learn.ppo import PPO, PPOConfig
from agile_newton.learn.runner import ars_iteration, evaluate, ppo_iteration
from agile_newton.learn.vec_env import EnvSpec, VecEnv

__all__ = [
    "ALGORITHMS",
    "ARSTrainer",
    "Algorithm",
    "PPOTrainer",
    "Trainer",
    "TrainerConfig",
    "concat_member_states",
    "make_trainer",
    "slice_member_state",
]

Algorithm = Literal["ppo", "ars"]
"""Name of a learning algorithm."""
TrainerConfig = PPOConfig | ARSConfig
"""Hyperparameters of any trainer."""


class Trainer(Protocol):
    """A learner of P independent policies trained in one batched environment.

    Its state is member-first: every tensor of :meth:`state_dict` has the member as its leading
    dimension, so the states of trainers of consecutive member blocks concatenate into the state
    of one trainer of the whole population.
    """

    config: TrainerConfig
    population: int
    normalizer: RunningNormalizer
    """Per-member observation statistics."""

    def train_iteration(
        self, env: VecEnv, obs: torch.Tensor, *, seed: int | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """One training iteration of every member.

        Args:
            env: The training env (``population`` equals P).
            obs: The env's current observations, ``(E, obs_dim)``.
            seed: Seed of an env reset, for a learner that resets the env every iteration.

        Returns:
            The observations to pass to the next call and per-member metrics of shape ``(P,)``;
            among them ``return_mean`` and ``success_rate`` of the iteration's training episodes
            (NaN where a member finished none) and, where the learner has a separate update,
            ``update_s``, its wall time [s].
        """
        ...

    def nonfinite_loss(self) -> torch.Tensor:
        """``(P,)`` bool: whether each member's loss in the last iteration held a NaN or an infinity."""
        ...

    def act_deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic actions ``(E, action_dim)`` for observations ``(E, obs_dim)``, E a multiple of P."""
        ...

    def inference_policy(self) -> torch.nn.Module:
        """The policy of a one-member trainer as a module, for export.

        It maps raw observations ``(B, obs_dim)`` to deterministic actions ``(B, action_dim)``,
        normalisation included.
        """
        ...

    def evaluate(self, env: VecEnv, *, horizon: int, seed: int | None = None) -> dict[str, torch.Tensor]:
        """Run deterministic first episodes of every env.

        Returns:
            Per-member ``return_mean``, ``return_max``, ``length_mean`` and ``success_rate``.
        """
        ...

    def state_dict(self) -> dict[str, Any]:
        """Full trainer state (member-first)."""
        ...

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a state of :meth:`state_dict`."""
        ...

    def member_state_dict(self, index: int) -> dict[str, Any]:
        """One member's policy and observation statistics (no population axis)."""
        ...

    def load_member_state_dict(
        self, state: Mapping[str, Any], members: Sequence[int] | torch.Tensor | None = None
    ) -> None:
        """Copy one member's state into some (default: all) members."""
        ...


class PPOTrainer(PPO):
    """The PPO algorithm driven by the runner: a :class:`Trainer`.

    Built as :class:`~agile_newton.learn.ppo.PPO` is (``PPOTrainer.for_env(env, ...)``).
    """

    def train_iteration(
        self, env: VecEnv, obs: torch.Tensor, *, seed: int | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """One rollout followed by one update (:func:`~agile_newton.learn.runner.ppo_iteration`).

        ``seed`` is unused: PPO never resets the env itself.
        """
        return ppo_iteration(self, env, obs)

    def evaluate(self, env: VecEnv, *, horizon: int, seed: int | None = None) -> dict[str, torch.Tensor]:
        """Deterministic first episodes of every env (:func:`~agile_newton.learn.runner.evaluate`)."""
        return evaluate(self, env, horizon=horizon, seed=seed)


class ARSTrainer(ARS):
    """The ARS algorithm driven by the runner: a :class:`Trainer`.

    Built as :class:`~agile_newton.learn.ars.ARS` is (``ARSTrainer.for_env(env, ...)``).
    """

    def train_iteration(
        self, env: VecEnv, obs: torch.Tensor | None = None, *, seed: int | None = None
    ) -> tuple[torch.Tensor | None, dict[str, torch.Tensor]]:
        """Run the perturbed rollouts of every member, then the update.

        The iteration is :func:`~agile_newton.learn.runner.ars_iteration`.

        ``obs`` is unused and returned as given: every iteration starts from ``env.reset(seed=seed)``.
        """
        return obs, ars_iteration(self, env, seed=seed)

    def evaluate(
        self, env: VecEnv, *, horizon: int | None = None, seed: int | None = None
    ) -> dict[str, torch.Tensor]:
        """The unperturbed policies' first episode in every env (:func:`~agile_newton.learn.runner.evaluate`).

        Episodes are at most ``horizon`` steps long (default ``config.horizon``).
        """
        return evaluate(self, env, horizon=self.config.horizon if horizon is None else horizon, seed=seed)


ALGORITHMS: dict[str, tuple[type[TrainerConfig], type[Trainer]]] = {
    "ppo": (PPOConfig, PPOTrainer),
    "ars": (ARSConfig, ARSTrainer),
}
"""Config and trainer class of each algorithm name."""


def make_trainer(algo: Algorithm, env: VecEnv | EnvSpec, *, config: TrainerConfig, seed: int) -> Trainer:
    """A trainer of ``algo`` sized for ``env`` (its layout, widths, population and device).

    Args:
        algo: ``"ppo"`` or ``"ars"``.
        env: The env, or its :class:`~agile_newton.learn.vec_env.EnvSpec`.
        config: Hyperparameters, of the algorithm's config class.
        seed: Seed of the run.

    Raises:
        ValueError: Unknown ``algo``, or a ``config`` of another algorithm.
    """
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose from {sorted(ALGORITHMS)}")
    config_class, trainer_class = ALGORITHMS[algo]
    if not isinstance(config, config_class):
        raise ValueError(f"{algo} needs a {config_class.__name__}, got a {type(config).__name__}")
    return trainer_class.for_env(env, config=config, seed=seed)


def concat_member_states(states: Sequence[Any]) -> Any:
    """Join member-first states (nested dicts/lists of tensors) of consecutive member blocks."""
    first = states[0]
    if isinstance(first, torch.Tensor):
        return torch.cat(list(states), dim=0)
    if isinstance(first, Mapping):
        return type(first)((key, concat_member_states([s[key] for s in states])) for key in first)
    if isinstance(first, (list, tuple)):
        return type(first)(concat_member_states(parts) for parts in zip(*states, strict=True))
    if any(s != first for s in states):
        raise ValueError(f"non-tensor state entries differ between the parts: {states}")
    return first


def slice_member_state(state: Any, members: range) -> Any:
    """The part of a member-first state that belongs to ``members`` (indices into its members)."""
    if isinstance(state, torch.Tensor):
        return state[members.start : members.stop].clone()
    if isinstance(state, Mapping):
        return type(state)((key, slice_member_state(value, members)) for key, value in state.items())
    if isinstance(state, (list, tuple)):
        return type(state)(slice_member_state(value, members) for value in state)
    return state
