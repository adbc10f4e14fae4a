"""Stage tasks with short episodes, for the tests that run a stage or a pipeline as on the command line."""

import dataclasses

from agile_newton.task import make_task

EPISODE_S = 0.05
"""Episode time limit of the short tasks [s]: 5 policy steps, so that every evaluation stays cheap."""


def short_task(stage, course="gap", **options):
    """:func:`agile_newton.task.make_task` with :data:`EPISODE_S` episodes (for ``train.stage.make_task``)."""
    return dataclasses.replace(make_task(stage, course, **options), episode_seconds=EPISODE_S)
