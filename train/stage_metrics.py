"""The CSV logs of a stage: ``metrics.csv`` (per member and iteration) and ``pbt.csv`` (PBT's exploits).

Both are appended to after every iteration and cut back to the checkpoint when a stage resumes
(:func:`truncate_log`), so that no iteration is logged twice.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from agile_newton.task import GAP_SIZE_BINS, LEVEL_QUANTILES
from train import checkpoint
from train.search import Exploit
from train.worker import LEARNING_METRICS, WorkerGroup

METRIC_FIELDS = (
    "iteration",
    "env_steps",
    "member",
    "train_return",
    "train_success",
    "eval_return",
    "eval_success",
    "progress",
    "iteration_s",
    "update_s",
    "cleared_gap",
    *(f"cleared_{edge:.2f}" for edge in GAP_SIZE_BINS),
    "mentor_target_rate",
    "reached_gap",
    "edge_speed",
    "longest_flight",
    "gap_size_mean",
    "cleared_size_max",
    "overflow_rate",
    *(f"level_gap_p{q}" for q in LEVEL_QUANTILES),
    *LEARNING_METRICS,
)
"""Columns of ``metrics.csv``. From ``cleared_gap`` to ``overflow_rate`` they describe the
training episodes that ended in the iteration (:meth:`agile_newton.env.MentorEnv.episode_statistics`):
the rate of clearing the gap, by gap size (``cleared_<lower edge of the bin>``), of reaching the
mentor target and of reaching the gap's near edge, the mean trunk speed there [m/s], the
longest flight [s], the mean gap size [m], the largest gap cleared [m] and the rate of episodes
ended by a full solver buffer (:attr:`agile_newton.sim.A1Sim.overflow`); the last ones are
the learner's (:data:`~train.worker.LEARNING_METRICS`)."""
EXPLOIT_FIELDS = (
    "iteration",
    "target",
    "source",
    "target_return",
    "source_return",
    "m1",
    "m2",
    "m3",
    "m4",
    "m5",
)
"""Columns of ``pbt.csv``: the member that took another's policy and perturbed mentor, the member it
came from, their returns over the PBT interval and the target's new mentor."""


def episode_diagnostics(group: WorkerGroup, results: list[dict]) -> dict[str, np.ndarray]:
    """The episode diagnostics columns of ``metrics.csv``, ``(population,)`` each."""
    by_size = np.concatenate([np.atleast_2d(r["cleared_gap_rate_by_size"]) for r in results])
    return {
        "cleared_gap": group.per_member(results, "cleared_gap_rate"),
        **{f"cleared_{edge:.2f}": by_size[:, i] for i, edge in enumerate(GAP_SIZE_BINS)},
        "mentor_target_rate": group.per_member(results, "mentor_target_rate"),
        "reached_gap": group.per_member(results, "reached_gap_rate"),
        "edge_speed": group.per_member(results, "edge_speed"),
        "longest_flight": group.per_member(results, "longest_flight"),
        "gap_size_mean": group.per_member(results, "gap_size_mean"),
        "cleared_size_max": group.per_member(results, "cleared_size_max"),
        "overflow_rate": group.per_member(results, "overflow_rate"),
        **{f"level_gap_p{q}": group.per_member(results, f"level_gap_p{q}") for q in LEVEL_QUANTILES},
    }


def write_metrics(path: Path, rows: list[dict]) -> None:
    """Append ``rows`` under the file's own header (:data:`METRIC_FIELDS` for a new file)."""
    new, fields = not path.exists(), list(METRIC_FIELDS)
    if not new:
        with path.open(newline="") as f:
            fields = next(csv.reader(f), None) or fields
    with checkpoint.writing(path), path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, restval="nan")
        if new:
            writer.writeheader()
        writer.writerows(rows)


def write_exploits(path: Path, iteration: int, exploits: Sequence[Exploit], returns: np.ndarray) -> None:
    """Append a row of ``pbt.csv`` per exploit of the PBT step after ``iteration``."""
    new = not path.exists()
    with checkpoint.writing(path), path.open("a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(EXPLOIT_FIELDS)
        for e in exploits:
            writer.writerow(
                [iteration, e.target, e.source, returns[e.target], returns[e.source], *e.mentor.tolist()]
            )


def truncate_log(path: Path, iterations_done: int, fields: tuple[str, ...] = ()) -> None:
    """Drop the rows of a CSV log past the checkpoint (all on a fresh start): no iteration twice.

    The columns become ``fields`` followed by any other columns the file has, older names
    translated (:data:`~train.checkpoint.RENAMED_COLUMNS`): a log of an older version gains the
    columns this one writes, NaN in its earlier rows.
    """
    if not path.exists():
        return
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        reader.fieldnames = [checkpoint.RENAMED_COLUMNS.get(n, n) for n in reader.fieldnames or []]
        columns = list(fields) + [n for n in reader.fieldnames if n not in fields]
        rows = [r for r in reader if _iteration(r) < iterations_done]
    with checkpoint.writing(path), path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, restval="nan")
        writer.writeheader()
        writer.writerows(rows)


def _iteration(row: dict) -> float:
    """The iteration of a CSV log row; infinite for a row that a failed write cut short."""
    if None in row.values():
        return math.inf
    try:
        return int(row["iteration"])
    except (TypeError, ValueError, KeyError):
        return math.inf


def finite_or_nan(x) -> float:
    """``x`` as a float, NaN where it is ``None`` or not finite (how the logs and summaries hold it)."""
    return float(x) if x is not None and math.isfinite(float(x)) else float("nan")
