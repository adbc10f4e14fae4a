"""The evaluation task of a stage, and the options that pick a stage result and its task.

:func:`evaluation_task` is the paper's per-stage evaluation task, optionally with the gap fixed
at one start and size; :class:`EpisodeOptions` are the command-line options of the tools that run
episodes of a stage result (evaluation, analysis, USD export).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from agile_newton.task import CourseName, Stage, TaskConfig, UniformCurriculum, final_task, fixed, make_task


@dataclasses.dataclass(kw_only=True)
class EpisodeOptions:
    """Command-line options shared by the tools that run episodes of a stage result."""

    checkpoint: Path
    """A stage result (best.pt) or a run directory (takes stage_3/best.pt, else the latest stage present)."""
    member: int | None = None
    """Use member N of a training state instead of a stage result: the current policy of a run that
    is still going (its last.pt, or the run directory's stage_<s>/last.pt)."""
    stage: Stage | None = None
    """Evaluation protocol (with or without mentor-target observations), and the stage taken from a run
    directory; default: the checkpoint's stage."""
    course: CourseName | None = None
    """Course: gap or hurdle; default: the course the checkpoint was trained on."""
    episode_seconds: float | None = None
    """Episode time limit [s]; default: the task's (4 s)."""
    device: str = "cpu"
    """Device for simulation and policy: cpu or cuda:N."""
    seed: int = 0
    """Seed of the envs' course draws."""


def evaluation_task(
    stage: Stage,
    course: CourseName,
    *,
    gap_start: float | None = None,
    gap_size: float | None = None,
    episode_seconds: float | None = None,
) -> TaskConfig:
    """The paper's evaluation task of a stage, ``final_task(make_task(stage, course))``.

    Stage 1: gap start 2 m, mentor target observed; stage 2: gap start ~ U(2, 3) m, mentor target
    observed; stage 3 and baseline: gap start ~ U(2, 3) m without mentor-target observations.

    Args:
        stage: Evaluation protocol.
        course: ``"gap"`` or ``"hurdle"``.
        gap_start: Fix the gap start at this value [m]; ``None`` keeps the protocol's draw.
        gap_size: Fix the gap size at this value [m]; ``None`` keeps the task's final size.
        episode_seconds: Time limit [s]; ``None`` keeps the task's.

    Raises:
        ValueError: The gap does not fit the course (:func:`~agile_newton.task.check_task`; the
            message names ``--gap-start`` and ``--gap-size`` as given), or a time limit that is not
            positive.
    """
    task = final_task(make_task(stage, course))
    try:
        if gap_start is not None:
            task = dataclasses.replace(task, gap_start=_only(gap_start))
        if gap_size is not None:
            task = dataclasses.replace(task, gap_size=_only(gap_size))
    except ValueError as exc:
        given = [f"--{name} {value:g}" for name, value in (("gap-start", gap_start), ("gap-size", gap_size))
                 if value is not None]
        raise ValueError(f"{', '.join(given)}: {exc}") from None
    if episode_seconds is not None:
        if not episode_seconds > 0.0:
            raise ValueError(f"episode_seconds must be positive, got {episode_seconds}")
        task = dataclasses.replace(task, episode_seconds=float(episode_seconds))
    return task


def _only(value: float) -> UniformCurriculum:
    """The draw that always gives ``value``."""
    return UniformCurriculum(low=value, high=fixed(value))
