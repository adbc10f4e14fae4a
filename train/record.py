"""First episodes of a stage result's policy: run, classified by how they ended, and recorded.

:func:`run_episodes` runs the deterministic policy for the first episode of every env and
classifies how each ended (:data:`~agile_newton.episode_record.OUTCOMES`); with an
:class:`EpisodeRecorder` it also keeps the body poses, motor records and mentor-target state of
every policy step, as :class:`~agile_newton.episode_record.EpisodeRecord` (its module gives the
time base). :func:`record_episode` records one episode of a stage result in a one-env world.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import torch
import warp as wp
from tqdm import tqdm

from agile_newton.episode_record import OUTCOMES, EpisodeRecord
from agile_newton.learn import run_first_episodes
from agile_newton.task import TaskConfig
from train.stage_result import PolicyCheckpoint

if TYPE_CHECKING:
    from agile_newton.env import MentorEnv


@dataclasses.dataclass(frozen=True)
class EpisodeResults:
    """First-episode results of every env, NumPy arrays of shape ``(E,)``.

    Attributes:
        outcome: Index into :data:`~agile_newton.episode_record.OUTCOMES`.
        episode_return: Undiscounted return.
        length: Policy steps.
        mean_forward_speed: Mean trunk velocity along the course over the episode [m/s].
        max_x: Farthest trunk position along the course in the episode [m].
        gap_start: Gap start of the episode [m].
        gap_size: Gap size of the episode [m].
        nonfinite_actions: Policy steps whose action held a NaN or an infinity.
        hurdle_touched: Whether a toe touched the hurdle's top in the episode
            (:meth:`~agile_newton.env.MentorEnv.hurdle_touch`; never on the gap course).
        com_peak: Highest robot centre of mass over the course surface while it was over the gap (or
            the hurdle) in the episode [m]; NaN if it never got there.
    """

    outcome: np.ndarray
    episode_return: np.ndarray
    length: np.ndarray
    mean_forward_speed: np.ndarray
    max_x: np.ndarray
    gap_start: np.ndarray
    gap_size: np.ndarray
    nonfinite_actions: np.ndarray
    hurdle_touched: np.ndarray
    com_peak: np.ndarray

    @staticmethod
    def concatenate(parts: list[EpisodeResults]) -> EpisodeResults:
        """Join the results of several batches."""
        return EpisodeResults(
            *(np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(EpisodeResults))
        )

    def take(self, count: int) -> EpisodeResults:
        """The first ``count`` episodes."""
        return EpisodeResults(*(getattr(self, f.name)[:count] for f in dataclasses.fields(EpisodeResults)))


class EpisodeRecorder:
    """Keeps the per-step state of every env of a :class:`~agile_newton.env.MentorEnv` run.

    Pass it to :func:`run_episodes`; afterwards :meth:`records` cuts each env's first episode.
    Everything stays on the env's device until :meth:`records`.
    """

    _MOTOR_FIELDS = (
        ("motor_torque", "torque"),
        ("motor_speed", "speed"),
        ("mechanical_power", "mechanical_power"),
        ("electrical_power", "electrical_power"),
    )

    def __init__(self):
        self._env = None
        self._frames: dict[str, list[torch.Tensor]] = {}

    def begin(self, env: MentorEnv) -> None:
        """Start recording after ``env.reset()``: the layout, mentor target and first poses."""
        self._env = env
        self._body_q = wp.to_torch(env.sim.body_q)
        self._motor = {name: wp.to_torch(getattr(env.sim.drive, attr)) for name, attr in self._MOTOR_FIELDS}
        self._layout = {
            "gap_start": wp.to_torch(env.course.gap_start).clone(),
            "gap_size": wp.to_torch(env.course.gap_size).clone(),
            "hurdle_height": wp.to_torch(env.course.hurdle_height).clone(),
            "mentor_target": env.mentor_target().clone(),
        }
        self._frames = {name: [] for name in ("body_q", "collected", "forward_velocity", *self._motor)}
        self._pose()

    def _pose(self) -> None:
        self._frames["body_q"].append(self._body_q.clone())
        self._frames["collected"].append(self._env.collected.clone())

    def step(self, info: dict[str, torch.Tensor]) -> None:
        """Record the step just taken (``info`` as :meth:`MentorEnv.step` returns it)."""
        self._frames["forward_velocity"].append(info["forward_velocity"].clone())
        for name, view in self._motor.items():
            self._frames[name].append(view.clone())
        self._pose()

    def records(self, results: EpisodeResults) -> list[EpisodeRecord]:
        """Each env's first episode, cut to its length."""
        env = self._env
        frames = {name: torch.stack(values).cpu().numpy() for name, values in self._frames.items()}
        # to the micrometre: float32 0.9 reads 0.9, not 0.8999999761581421
        layout = {
            name: np.round(value.cpu().numpy().astype(np.float64), 6) for name, value in self._layout.items()
        }
        out = []
        for i in range(env.num_envs):
            n = int(results.length[i])
            out.append(
                EpisodeRecord(
                    dt=env.dt,
                    course=env.task.course,
                    gap_start=float(layout["gap_start"][i]),
                    gap_size=float(layout["gap_size"][i]),
                    hurdle_height=float(layout["hurdle_height"][i]),
                    use_mentor=env.task.use_mentor,
                    mentor_target=layout["mentor_target"][i],
                    outcome=OUTCOMES[int(results.outcome[i])],
                    episode_return=float(results.episode_return[i]),
                    body_q=frames["body_q"][:n, i],
                    collected=frames["collected"][:n, i],
                    **{name: frames[name][:n, i] for name in ("forward_velocity", *self._motor)},
                )
            )
        return out


@torch.no_grad()
def run_episodes(
    env: MentorEnv,
    act: Callable[[torch.Tensor], torch.Tensor],
    *,
    seed: int,
    recorder: EpisodeRecorder | None = None,
    desc: str | None = None,
) -> EpisodeResults:
    """Reset ``env`` and run ``act`` until the first episode of every env has ended.

    Episodes end by the env's own rules (success, a fall, or the time limit), so the loop takes
    at most ``env.max_episode_steps`` steps. What an env does after its first episode is ignored.

    Args:
        env: A :class:`~agile_newton.env.MentorEnv`.
        act: Maps observations ``(E, obs_dim)`` to actions ``(E, action_dim)``.
        seed: Passed to ``env.reset`` (draws the course layouts).
        recorder: Records every step when given.
        desc: Label of a progress bar (stderr, in policy steps); ``None`` shows none.
    """
    e, dev = env.num_envs, env.device
    layout: dict[str, torch.Tensor] = {}
    outcome = torch.full((e,), OUTCOMES.index("timeout"), dtype=torch.long, device=dev)
    speed_sum = torch.zeros(e, device=dev)
    max_x = torch.full((e,), -math.inf, device=dev)
    nonfinite_actions = torch.zeros(e, dtype=torch.long, device=dev)
    touched = torch.zeros(e, dtype=torch.bool, device=dev)
    com_peak = torch.full((e,), -math.inf, device=dev)
    bar = tqdm(
        total=env.max_episode_steps,
        desc=desc,
        unit="step",
        file=sys.stderr,
        leave=False,
        dynamic_ncols=True,
        disable=desc is None,
    )

    def after_reset() -> None:
        layout["gap_start"] = wp.to_torch(env.course.gap_start).clone()
        layout["gap_size"] = wp.to_torch(env.course.gap_size).clone()
        if recorder is not None:
            recorder.begin(env)

    def after_step(info: dict[str, torch.Tensor], alive: torch.Tensor, done: torch.Tensor) -> None:
        if recorder is not None:
            recorder.step(info)
        speed_sum.add_(torch.where(alive, info["forward_velocity"], 0.0))
        torch.maximum(max_x, torch.where(alive, info["trunk_x"], -math.inf), out=max_x)
        nonfinite_actions.add_(alive & info["nonfinite_action"])
        # the state after the step, but for an episode's last, which the auto-reset has replaced
        running = alive & ~done
        touched.logical_or_(running & env.hurdle_touch())
        com = env.com_position()
        start, size = layout["gap_start"], layout["gap_size"]
        over = running & (com[:, 0] >= start) & (com[:, 0] <= start + size)
        torch.maximum(com_peak, torch.where(over, com[:, 2], -math.inf), out=com_peak)
        ended = alive & done
        for name in OUTCOMES[:-1]:  # a timeout is the default
            outcome.masked_fill_(ended & info[name], OUTCOMES.index(name))
        bar.update()

    first = run_first_episodes(
        env, act, horizon=env.max_episode_steps, seed=seed, after_reset=after_reset, after_step=after_step
    )
    bar.close()
    return EpisodeResults(
        outcome=outcome.cpu().numpy(),
        episode_return=first.returns.cpu().numpy(),
        length=first.lengths.cpu().numpy(),
        mean_forward_speed=(speed_sum / first.lengths.clamp(min=1)).cpu().numpy(),
        max_x=max_x.cpu().numpy(),
        gap_start=layout["gap_start"].cpu().numpy(),
        gap_size=layout["gap_size"].cpu().numpy(),
        nonfinite_actions=nonfinite_actions.cpu().numpy(),
        hurdle_touched=touched.cpu().numpy(),
        com_peak=torch.where(torch.isfinite(com_peak), com_peak, math.nan).cpu().numpy(),
    )


def record_episode(
    policy: PolicyCheckpoint, task: TaskConfig, *, device: str = "cpu", seed: int = 0, desc: str | None = None
) -> tuple[EpisodeRecord, MentorEnv]:
    """Run and record one first episode of ``policy`` on ``task`` in a one-env world.

    Args:
        policy: The stage result to run (its mentor places the target).
        task: The episode's task (e.g. from :func:`~train.evaluation_task.evaluation_task` with a fixed gap).
        device: Warp device name.
        seed: Seed of the env.
        desc: Progress-bar label; ``None`` shows none.

    Returns:
        ``(record, env)``: the :class:`~agile_newton.episode_record.EpisodeRecord` and the env (its
        ``sim.model`` describes the bodies and shapes the poses refer to).
    """
    env = policy.env(1, task=task, device=device, seed=seed)
    trainer = policy.trainer(env.device)
    recorder = EpisodeRecorder()
    results = run_episodes(env, trainer.act_deterministic, seed=seed, recorder=recorder, desc=desc)
    return recorder.records(results)[0], env
