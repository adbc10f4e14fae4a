"""Augmented Random Search V2-t (Mania, Guy and Recht 2018) for a population of policies.

Every iteration, member ``p`` draws N Gaussian directions ``delta_k`` in its flat parameter space
and runs the policies ``theta_p + nu * delta_k`` and ``theta_p - nu * delta_k``. All members'
perturbations run side by side in one batched environment of ``P * 2N`` envs: member ``p`` owns
the block ``[p * 2N, (p + 1) * 2N)``, in which env ``2k`` runs ``+delta_k`` and env ``2k + 1`` runs
``-delta_k``. Each env's return is the undiscounted sum of rewards of its first episode (cut at the
horizon). The ``b`` directions with the largest ``max(r+_k, r-_k)`` give the update

    theta_p += alpha / (b * sigma_R) * sum_k (r+_k - r-_k) delta_k,

where ``sigma_R`` is the standard deviation of the 2b returns used. Observations are normalised by
per-member running statistics over every state visited in the member's rollouts ("V2"); the
statistics are frozen during a rollout and merged after it.

The algorithm steps no env: its driver runs the parameter sets of :meth:`ARS.perturbations`
through :meth:`ARS.policy_actions` and hands the returns to :meth:`ARS.update`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from agile_newton.errors import OptionError
from agile_newton.learn.networks import ARSPolicy, load_member_state_dict, member_state_dict
from agile_newton.learn.normalizer import RunningNormalizer
from agile_newton.learn.options import POSITIVE, POSITIVE_INT, WIDTHS, check_fields, flag
from agile_newton.learn.vec_env import VecEnv
from agile_newton.seeding import MemberStreams

__all__ = ["ARS", "ARSConfig"]


@dataclasses.dataclass(kw_only=True)
class ARSConfig:
    """ARS hyperparameters (defaults from the PyBullet PMTG Laikago ARS example, unless noted).

    Attributes:
        step_size: alpha, the update step size.
        noise_std: nu, the standard deviation of the parameter perturbations.
        num_directions: N, directions sampled per member and iteration (2N rollouts).
        num_top_directions: b <= N, directions used in the update.
        horizon: Maximum policy steps per rollout (chosen: 1000, i.e. 10 s at 100 Hz; the env's
            own time limit normally ends episodes first).
        hidden_dims: Hidden widths of the policy (paper: two layers of 32, tanh here).
        observation_clip: Clip of the normalised observations.
    """

    step_size: float = 0.02
    noise_std: float = 0.03
    num_directions: int = 16
    num_top_directions: int = 16
    horizon: int = 1000
    hidden_dims: tuple[int, ...] = (32, 32)
    observation_clip: float = 10.0

    def validate(self, prefix: str = "--ars.") -> None:
        """Raise :class:`~agile_newton.errors.OptionError` for a value that cannot work.

        The error names the option: ``prefix`` followed by the field's name.
        """
        check_fields(self, _ARS_RULES, prefix)
        if self.num_top_directions > self.num_directions:
            raise OptionError(
                f"{flag(prefix, 'num_top_directions')} {self.num_top_directions} is above "
                f"{flag(prefix, 'num_directions')} {self.num_directions}"
            )

    @property
    def envs_per_member(self) -> int:
        """Envs a member's rollouts run in: ``2 x num_directions``."""
        return 2 * self.num_directions

    def validate_for_env(self, *, envs_per_member: int, action_dim: int, prefix: str = "--ars.") -> None:
        """Raise :class:`~agile_newton.errors.OptionError` unless ``envs_per_member`` matches.

        The env must run :attr:`envs_per_member` envs per member; every action width fits ARS.
        """
        if envs_per_member != self.envs_per_member:
            raise OptionError(
                f"ARS needs 2 x {flag(prefix, 'num_directions')} = {self.envs_per_member} envs per member, "
                f"got {envs_per_member}"
            )


_ARS_RULES = {
    "step_size": POSITIVE,
    "noise_std": POSITIVE,
    "num_directions": POSITIVE_INT,
    "num_top_directions": POSITIVE_INT,
    "horizon": POSITIVE_INT,
    "hidden_dims": WIDTHS,
    "observation_clip": POSITIVE,
}


class ARS:
    """ARS V2-t of P independent policies (see module docstring)."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        population: int,
        *,
        config: ARSConfig,
        device: torch.device | str,
        seed: int,
        first_member: int = 0,
    ) -> None:
        """Creates policies and normaliser.

        Args:
            obs_dim: Observation width.
            action_dim: Action width.
            population: Number of members P.
            config: Hyperparameters.
            device: Device of all tensors.
            seed: Seed of the run; each member's initialisation and directions come from streams
                of its own (:class:`~agile_newton.seeding.MemberStreams`).
            first_member: Index of this trainer's first member in the whole population.
        """
        members = range(first_member, first_member + population)
        if not 1 <= config.num_top_directions <= config.num_directions:
            raise ValueError(
                f"need 1 <= num_top_directions ({config.num_top_directions}) <= "
                f"num_directions ({config.num_directions})"
            )
        self.config = config
        self.device = torch.device(device)
        self.population = population
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.policy = ARSPolicy(obs_dim, action_dim, hidden_dims=config.hidden_dims)
        init_streams = MemberStreams(seed, members, purpose="ars init", device="cpu")
        self.params = self.policy.init_params(population, streams=init_streams, device=self.device)
        self.normalizer = RunningNormalizer(
            population, obs_dim, clip=config.observation_clip, device=self.device
        )
        self.streams = MemberStreams(seed, members, purpose="ars", device=self.device)
        """Per-member streams of the perturbation directions."""

    @classmethod
    def for_env(cls, env: VecEnv, *, config: ARSConfig, seed: int) -> ARS:
        """Creates a trainer sized for ``env`` (its widths, population and device)."""
        return cls(
            env.obs_dim,
            env.action_dim,
            env.population,
            config=config,
            device=env.device,
            seed=seed,
            first_member=env.first_member,
        )

    @property
    def num_envs(self) -> int:
        """Envs the training env must have: ``P * 2N``."""
        return self.population * self.config.envs_per_member

    def policy_actions(self, params: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """Actions of ``M`` parameter sets, each driving ``E / M`` consecutive envs.

        Args:
            params: ``(M, num_params)``; set ``m`` belongs to member ``m * P // M``.
            obs: Raw observations ``(E, obs_dim)``.

        Returns:
            Actions ``(E, action_dim)``.
        """
        obs_n = self.normalizer(obs.view(self.population, -1, self.obs_dim))
        return self.policy(params, obs_n.reshape(params.shape[0], -1, self.obs_dim)).reshape(obs.shape[0], -1)

    @torch.no_grad()
    def act_deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions of the unperturbed policies.

        Args:
            obs: Observations of shape ``(E, obs_dim)``, E a multiple of P.

        Returns:
            Actions of shape ``(E, action_dim)``.
        """
        return self.policy_actions(self.params, obs)

    @torch.no_grad()
    def perturbations(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Draws every member's N directions of this iteration and the parameters they perturb.

        Returns:
            Directions ``(P, N, num_params)`` and the ``P * 2N`` perturbed parameter sets
            ``(P * 2N, num_params)``, in the env order of the module docstring.
        """
        cfg = self.config
        p, n = self.population, cfg.num_directions
        deltas = self.streams.randn(n, self.policy.num_params)
        signs = torch.tensor([1.0, -1.0], device=self.device).view(1, 1, 2, 1)
        perturbed = self.params.view(p, 1, 1, -1) + cfg.noise_std * signs * deltas.unsqueeze(2)
        return deltas, perturbed.reshape(p * n * 2, -1)

    @torch.no_grad()
    def update(
        self, deltas: torch.Tensor, returns: torch.Tensor, visited: RunningNormalizer
    ) -> dict[str, torch.Tensor]:
        """Steps every member along its top directions and merges the statistics of the visited states.

        Args:
            deltas: Directions of :meth:`perturbations`, ``(P, N, num_params)``.
            returns: Return of each perturbed rollout, ``(P * 2N,)`` in the env order.
            visited: Per-member statistics of the observations of those rollouts.

        Returns:
            Per-member ``reward_std`` (sigma_R), ``update_norm`` (norm of the parameter change),
            ``learning_rate`` (the step size alpha) and ``noise_std`` (nu), each ``(P,)``.
        """
        cfg = self.config
        p, n, b = self.population, cfg.num_directions, cfg.num_top_directions
        returns = returns.view(p, n, 2)
        r_plus, r_minus = returns[..., 0], returns[..., 1]
        top = torch.maximum(r_plus, r_minus).topk(b, dim=1).indices
        r_plus, r_minus = r_plus.gather(1, top), r_minus.gather(1, top)
        reward_std = torch.cat((r_plus, r_minus), dim=1).std(dim=1, unbiased=False)
        scale = cfg.step_size / (b * torch.where(reward_std > 1e-8, reward_std, 1.0))
        top_deltas = deltas.gather(1, top.unsqueeze(-1).expand(-1, -1, self.policy.num_params))
        step = scale.unsqueeze(-1) * ((r_plus - r_minus).unsqueeze(-1) * top_deltas).sum(dim=1)
        self.params += step
        self.normalizer.merge(visited.mean, visited.var, visited.count)
        return {
            "reward_std": reward_std,
            "update_norm": step.norm(dim=1),
            "learning_rate": torch.full_like(reward_std, cfg.step_size),
            "noise_std": torch.full_like(reward_std, cfg.noise_std),
        }

    def nonfinite_loss(self) -> torch.Tensor:
        """``(P,)`` bool, all false: random search has no loss."""
        return torch.zeros(self.population, dtype=torch.bool, device=self.device)

    def inference_policy(self) -> nn.Module:
        """The unperturbed policy of a one-member trainer as a module, normalisation included.

        It maps raw observations ``(B, obs_dim)`` to actions ``(B, action_dim)``.
        """
        return _InferencePolicy(self)

    def state_dict(self) -> dict[str, Any]:
        """Full trainer state (parameters, normaliser, random streams); every tensor is member-first."""
        return {
            "params": self.params.clone(),
            "normalizer": self.normalizer.state_dict(),
            "streams": self.streams.get_state(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restores a state returned by :meth:`state_dict` (same population and sizes)."""
        self.params.copy_(state["params"])
        self.normalizer.load_state_dict(state["normalizer"])
        self.streams.set_state(state["streams"])

    def member_state_dict(self, index: int) -> dict[str, Any]:
        """One member's flat parameters and observation statistics (no population axis).

        Args:
            index: Member index.

        Returns:
            ``{"params": (num_params,), "normalizer": ...}``.
        """
        return {"params": self.params[index].clone(), "normalizer": member_state_dict(self.normalizer, index)}

    def load_member_state_dict(
        self, state: Mapping[str, Any], members: Sequence[int] | torch.Tensor | None = None
    ) -> None:
        """Copies one member's state into some (default: all) members, e.g. to warm-start.

        Args:
            state: Output of :meth:`member_state_dict`.
            members: Members to overwrite; ``None`` overwrites every member.
        """
        params = state["params"].to(self.params)
        if members is None:
            self.params.copy_(params.expand_as(self.params))
        else:
            index = torch.as_tensor(members, dtype=torch.long, device=self.device)
            self.params.index_copy_(0, index, params.expand(len(index), -1).contiguous())
        load_member_state_dict(self.normalizer, state["normalizer"], members)


class _InferencePolicy(nn.Module):
    """One member's unperturbed policy of :meth:`ARS.inference_policy`."""

    def __init__(self, ars: ARS):
        super().__init__()
        self.normalizer = ars.normalizer
        self.policy = ars.policy
        self.register_buffer("params", ars.params.clone())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy(self.params, self.normalizer(obs.unsqueeze(0))).squeeze(0)
