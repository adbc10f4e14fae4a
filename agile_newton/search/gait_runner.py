"""Gait programs run open loop from perturbed starts on the flat track, in one batched world.

A gait program (:attr:`agile_newton.pmtg.PMTGConfig.gait`) runs as the zero action, with no policy
and no feedback, from rest on the flat track (:mod:`agile_newton.flat_track`) for ``seconds``,
from perturbed starts (:mod:`agile_newton.search.starts`). A start scores its mean speed [m/s];
one that falls scores ``(distance - fall_cost) / seconds`` instead.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np
import torch

from agile_newton.flat_track import flat_task, speeds
from agile_newton.pmtg import PMTGConfig
from agile_newton.search.starts import PerturbedStarts, StartPerturbation

__all__ = ["GaitRunOptions", "ProgramRunner"]


class GaitRunOptions(Protocol):
    """What :class:`ProgramRunner` reads of its options (``train.gait_search.Args`` has them)."""

    seconds: float
    """Duration of each run from rest [s]."""
    fall_cost: float
    """Distance a fall costs [m]."""
    perturbation: StartPerturbation
    """Perturbation of the starts."""
    device: str
    """Device: cpu or cuda:N."""
    seed: int
    """Seed of the env."""


class ProgramRunner:
    """Runs gait programs open loop from perturbed starts, in one batched world.

    Args:
        num_envs: Envs of the world (programs x starts per call).
        args: Options (duration, fall cost, perturbation, device, seed).
        pmtg: Trajectory-generator settings; their ``gait`` is replaced by each call's programs.
    """

    def __init__(self, num_envs: int, args: GaitRunOptions, pmtg: PMTGConfig):
        from agile_newton.env import MentorEnv

        self.env = MentorEnv(
            num_envs,
            task=flat_task(episode_seconds=args.seconds),
            device=args.device,
            seed=args.seed,
            pmtg_config=dataclasses.replace(pmtg, gait=()),
        )
        self.args = args
        self.env_steps = 0
        self.starts = PerturbedStarts(self.env, args.perturbation)
        self._zero = torch.zeros(num_envs, self.env.action_dim, device=self.env.device)

    def run(self, programs: np.ndarray, rng: np.random.Generator, *, seed: int) -> dict[str, np.ndarray]:
        """Run ``programs`` ``(K, GAIT_DIM)``, each from ``num_envs / K`` new perturbed starts.

        Returns:
            ``(K, starts)`` arrays: ``score`` (see the module docstring), ``mean_speed``,
            ``peak_speed`` [m/s] and ``fell``.
        """
        env, k = self.env, len(programs)
        starts = env.num_envs // k
        gait = torch.as_tensor(np.repeat(programs, starts, axis=0), dtype=torch.float32, device=env.device)
        env.pmtg.set_gait(gait)
        self.starts.draw(rng)
        before = env.total_env_steps
        s = speeds(lambda obs: self._zero, env, seed=seed)
        self.env_steps += env.total_env_steps - before
        score = np.where(
            s["fell"], (s["distance"] - self.args.fall_cost) / self.args.seconds, s["mean_speed"]
        )
        return {key: value.reshape(k, starts) for key, value in {**s, "score": score}.items()}
