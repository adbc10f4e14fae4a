"""The flat track, and how fast deterministic episodes run on it.

The flat track is the baseline task (no mentor; the reward is the progress toward the track end)
with its gap moved to the end of the track (:data:`GAP_START`, :data:`GAP_SIZE`), so the first
5.9 m are flat. :func:`speeds` runs one deterministic episode per env from rest at x = 0 and
measures its mean speed (where the trunk got to, over the time it took; an episode that reaches
5.9 m ends there), its peak speed (trunk x over :data:`PEAK_WINDOW_S` windows) and how it
ended. ``benchmarks.top_speed`` measures trained policies with it, the gait search
open-loop gait programs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import torch
import warp as wp

from agile_newton.task import TaskConfig, UniformCurriculum, fixed, make_task

GAP_START = 5.9
"""Gap start of the flat track [m]: the gap rule needs a gap within the 6 m track."""
GAP_SIZE = 0.1
"""Gap size of the flat track [m]."""
PEAK_WINDOW_S = 0.1
"""Window of the peak speed [s]."""


def flat_task(*, episode_seconds: float = 4.0) -> TaskConfig:
    """The baseline task with the gap at the end of the track; episodes of ``episode_seconds`` [s]."""
    return dataclasses.replace(
        make_task("baseline"),
        gap_start=UniformCurriculum(low=GAP_START, high=fixed(GAP_START)),
        gap_size=UniformCurriculum(low=GAP_SIZE, high=fixed(GAP_SIZE)),
        episode_seconds=episode_seconds,
    )


@torch.no_grad()
def speeds(act: Callable[[torch.Tensor], torch.Tensor], env, *, seed: int) -> dict[str, np.ndarray]:
    """Run every env's first episode from a reset with actions ``act(obs)``.

    Args:
        act: Observations ``(E, obs_dim)`` to actions ``(E, action_dim)``, e.g. a trainer's
            ``act_deterministic``.
        env: A :class:`~agile_newton.env.MentorEnv` on the flat track (:func:`flat_task`).
        seed: Seed of the reset.

    Returns:
        Per env: ``distance`` [m] (trunk x at the end of the episode from where it started),
        ``mean_speed`` and ``peak_speed`` [m/s], ``fell`` (the episode ended in a fall) and
        ``reached_end`` (the trunk got to :data:`GAP_START`).
    """
    n, dt = env.num_envs, env.dt
    window = max(1, round(PEAK_WINDOW_S / dt))
    obs = env.reset(seed=seed)
    xs = [wp.to_torch(env.sim.joint_q)[:, 0].clone()]
    alive = torch.ones(n, dtype=torch.bool, device=env.device)
    end_x = xs[0].clone()
    end_t = torch.full((n,), env.max_episode_steps * dt, device=env.device)
    fell = torch.zeros(n, dtype=torch.bool, device=env.device)
    reached = torch.zeros(n, dtype=torch.bool, device=env.device)
    for step in range(env.max_episode_steps):
        obs, _, terminated, truncated, info = env.step(act(obs))
        x = torch.where(alive, info["trunk_x"], xs[-1])
        xs.append(x)
        done = alive & (terminated | truncated)
        end_x = torch.where(alive, x, end_x)
        end_t = torch.where(done, (step + 1) * dt, end_t)
        fell |= done & (info["fell_over"] | info["fell_into_gap"])
        reached |= done & (x >= GAP_START)
        alive &= ~done
        if not alive.any():
            break
    trace = torch.stack(xs)  # (steps + 1, n); frozen after the episode ends
    peak = ((trace[window:] - trace[:-window]) / (window * dt)).amax(dim=0)
    return {
        "distance": (end_x - xs[0]).cpu().numpy(),
        "mean_speed": ((end_x - xs[0]) / end_t).cpu().numpy(),
        "peak_speed": peak.cpu().numpy(),
        "fell": fell.cpu().numpy(),
        "reached_end": reached.cpu().numpy(),
    }
