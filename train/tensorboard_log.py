"""The TensorBoard copy of a stage's ``metrics.csv`` (``--logger tensorboard``).

This is how rsl_rl and legged_gym log their runs.

``metrics.csv`` is always written. With ``--logger tensorboard`` every row of it also goes to the
event files in ``RUN_DIR/stage_<s>/tensorboard/``: each column but ``iteration``, ``env_steps``
and ``member`` as the scalar ``<column>/member_<p>`` at step ``iteration`` (NaN values are left
out). A resumed stage drops the events from the iterations it runs again, as ``metrics.csv``
drops their rows. Watch a run with ``tensorboard --logdir RUN_DIR``.

TensorBoard is an optional dependency: ``pip install 'agile-newton[tensorboard]'``.
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal

from agile_newton.errors import OptionError

__all__ = ["EVENT_DIR", "Logger", "TensorBoardLog", "check_logger"]

Logger = Literal["csv", "tensorboard"]
"""Where a stage writes its metrics: ``metrics.csv`` only, or also TensorBoard event files."""
EVENT_DIR = "tensorboard"
"""Directory of the event files in the stage's directory."""
_ROW_KEYS = ("iteration", "env_steps", "member")
"""Columns of a row that say where it belongs rather than what was measured."""


def check_logger(logger: Logger) -> None:
    """Raise :class:`~agile_newton.errors.OptionError` if ``logger`` cannot write here.

    For ``"tensorboard"``, that is when the tensorboard package is not installed.
    """
    if logger == "tensorboard" and importlib.util.find_spec("tensorboard") is None:
        raise OptionError(
            "--logger tensorboard needs the tensorboard package: pip install 'agile-newton[tensorboard]'"
        )


class TensorBoardLog:
    """The event files of one stage.

    Args:
        directory: Directory of the event files (made if missing).
        first_iteration: The first iteration this run writes: events of it and later ones that
            an interrupted run left are dropped.
    """

    def __init__(self, directory: Path, *, first_iteration: int):
        from torch.utils.tensorboard import SummaryWriter

        self._writer = SummaryWriter(log_dir=str(directory), purge_step=first_iteration)

    def write(self, rows: Sequence[Mapping[str, float]]) -> None:
        """Write rows of ``metrics.csv`` (one member and iteration each) and flush them."""
        for row in rows:
            tag = f"member_{int(row['member'])}"
            for key, value in row.items():
                if key not in _ROW_KEYS and math.isfinite(value):
                    self._writer.add_scalar(f"{key}/{tag}", float(value), global_step=int(row["iteration"]))
        self._writer.flush()

    def close(self) -> None:
        """Flush and close the event file."""
        self._writer.close()
