"""Learning curves of a run directory, drawn like the paper's figures.

Example::

    python -m train.plot runs/gap
    python -m train.plot runs/gap --out figures/gap

Reads ``RUN_DIR/stage_<s>/metrics.csv`` of stages 1, 2, 3 and the baseline, whichever exist, and
writes into ``RUN_DIR/plots/`` (or ``--out``):

* ``returns.png``: the training return (top) and the evaluation return on the end state of each
  stage's curriculum (bottom);
* ``success.png``: the same for the success rate;
* ``diagnostics.png`` (runs whose ``metrics.csv`` has them): of the training episodes, the rate
  of clearing the gap, that rate by gap size (stage 1), the mentor-target rate, the speed
  at the gap's near edge and the longest flight;
* ``learning.png`` (runs whose ``metrics.csv`` has them): the learner's figures of every
  iteration (:data:`train.worker.LEARNING_METRICS`), one line per member.

With ``--replicates`` (the same run at other seeds) it also writes the paper's learning-curve
figure, ``seeds_returns.png`` and ``seeds_success.png``: every stage's population mean against env
steps per member, its mean over the seeds with a band from the lowest to the highest seed, the
baseline beside it.

The x axis is env steps per member, the stages one after another; each stage shows the mean over
its population with a band from the worst to the best member. The baseline starts at zero on the
same axis.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np
import tyro
from matplotlib.figure import Figure
from matplotlib.ticker import EngFormatter

from train.checkpoint import RENAMED_COLUMNS
from train.errors import INPUT_ERRORS, exit_on_error

STAGE_ORDER = ("1", "2", "3")
"""Stages placed one after another on the x axis."""
STYLE = {
    "1": ("stage 1", "tab:blue"),
    "2": ("stage 2", "tab:orange"),
    "3": ("stage 3", "tab:green"),
    "baseline": ("baseline", "tab:gray"),
}
"""Legend label and colour of every stage."""
COLUMNS = ("iteration", "env_steps", "member", "train_return", "train_success", "eval_return", "eval_success")
"""Columns of ``metrics.csv`` that the plots read."""
DIAGNOSTICS = (
    ("cleared_gap", "cleared the gap", (-0.05, 1.05)),
    ("mentor_target_rate", "mentor target reached", (-0.05, 1.05)),
    ("reached_gap", "reached the gap", (-0.05, 1.05)),
    ("edge_speed", "speed at the near edge [m/s]", None),
    ("longest_flight", "longest flight [s]", None),
    ("gap_size_mean", "mean gap of the episodes [m]", None),
    ("cleared_size_max", "largest gap cleared [m]", None),
    ("level_gap_p50", "median gap level of the envs [m]", None),
)
"""Episode diagnostics columns (read where present), their axis labels and limits."""
LEARNING = (
    ("learning_rate", "learning rate (ARS: step size)", True),
    ("kl", "KL divergence", True),
    ("action_std_tg", "action std, TG actions", False),
    ("action_std_residual", "action std, residuals", False),
    ("entropy", "entropy", False),
    ("value_loss", "value loss", True),
    ("surrogate_loss", "surrogate loss", False),
    ("clip_fraction", "clip fraction", False),
    ("grad_norm", "gradient norm before clipping", True),
    ("noise_std", "parameter noise std (ARS)", False),
)
"""The learner's columns (read where present), their axis labels and whether their y axis is
logarithmic (where every value drawn is positive)."""
GAP_SIZE_PREFIX = "cleared_0"
"""Columns of the clearing rate by gap size start with this (``cleared_0.30``, ...)."""


@dataclasses.dataclass(frozen=True)
class Curve:
    """A population metric against env steps per member: mean and range over the members.

    Attributes:
        steps: Env steps per member at each point, increasing.
        mean: Mean over the members that measured the metric there.
        low: Smallest member value.
        high: Largest member value.
    """

    steps: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray


@dataclasses.dataclass(frozen=True)
class StageMetrics:
    """One stage's ``metrics.csv`` as float columns.

    Attributes:
        columns: Column name to values, one per row.
        population: Number of members.
    """

    columns: dict[str, np.ndarray]
    population: int

    @property
    def env_steps_per_member(self) -> float:
        """Env steps per member of the whole stage."""
        return float(self.columns["env_steps"].max()) / self.population

    def curve(self, metric: str, *, offset: float = 0.0) -> Curve:
        """The population curve of one column, at the iterations where any member measured it.

        Args:
            metric: Column name, e.g. ``"train_return"`` or ``"eval_return"``.
            offset: Env steps per member added to the x values (the stages before this one).

        Returns:
            The curve; empty arrays when no member measured the metric.
        """
        c = self.columns
        points = []
        for iteration in np.unique(c["iteration"]):
            rows = c["iteration"] == iteration
            values = c[metric][rows]
            values = values[np.isfinite(values)]
            if values.size:
                steps = offset + c["env_steps"][rows].max() / self.population
                points.append((steps, values.mean(), values.min(), values.max()))
        steps, mean, low, high = np.array(points, dtype=float).reshape(-1, 4).T
        return Curve(steps=steps, mean=mean, low=low, high=high)

    def member_curves(self, metric: str, *, offset: float = 0.0) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Every member's values of one column, at the iterations where it measured it.

        Args:
            metric: Column name, e.g. ``"kl"``.
            offset: Env steps per member added to the x values (the stages before this one).

        Returns:
            Member index to its env steps per member and values; members that never measured
            the metric are left out.
        """
        c = self.columns
        curves = {}
        for member in np.unique(c["member"]):
            rows = (c["member"] == member) & np.isfinite(c[metric])
            if rows.any():
                curves[int(member)] = (offset + c["env_steps"][rows] / self.population, c[metric][rows])
        return curves


def read_metrics(path: Path) -> StageMetrics:
    """Read one stage's ``metrics.csv``.

    Raises:
        ValueError: The file lacks a needed column, holds no rows or a non-numeric value.
    """
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        fields = tuple(RENAMED_COLUMNS.get(name, name) for name in reader.fieldnames or ())
        reader.fieldnames = list(fields)
        missing = [name for name in COLUMNS if name not in fields]
        if missing:
            raise ValueError(f"{path} lacks the columns {', '.join(missing)}")
        rows = list(reader)
    if not rows:
        raise ValueError(f"{path} holds no rows")
    optional = [name for name, _, _ in (*DIAGNOSTICS, *LEARNING) if name in fields]
    optional += [name for name in fields if name.startswith(GAP_SIZE_PREFIX)]
    try:
        columns = {name: np.array([float(row[name]) for row in rows]) for name in (*COLUMNS, *optional)}
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return StageMetrics(columns=columns, population=len(np.unique(columns["member"])))


def read_run(run_dir: Path) -> dict[str, StageMetrics]:
    """Read the metrics of every stage in a run directory (stages 1, 2, 3, then the baseline).

    Raises:
        ValueError: The directory holds no stage metrics, or one is unreadable.
    """
    stages = {}
    for stage in (*STAGE_ORDER, "baseline"):
        path = run_dir / f"stage_{stage}" / "metrics.csv"
        if path.is_file():
            stages[stage] = read_metrics(path)
    if not stages:
        raise ValueError(f"{run_dir} holds no stage results (no stage_<s>/metrics.csv)")
    return stages


def _draw(ax, curve: Curve, color: str, label: str, *, dashed: bool) -> None:
    if not curve.steps.size:
        return
    if curve.steps.size == 1:
        ax.errorbar(
            curve.steps,
            curve.mean,
            yerr=[curve.mean - curve.low, curve.high - curve.mean],
            fmt="o",
            color=color,
            capsize=3,
            label=label,
        )
        return
    ax.plot(curve.steps, curve.mean, "--" if dashed else "-o", color=color, label=label, markersize=3)
    ax.fill_between(curve.steps, curve.low, curve.high, color=color, alpha=0.2, linewidth=0)


def plot_metric(
    stages: dict[str, StageMetrics],
    metric: str,
    *,
    ylabel: str,
    path: Path,
    ylim: tuple[float, float] | None = None,
) -> Path:
    """Write one figure: training (top) and evaluation (bottom) values of ``metric`` per stage.

    Args:
        stages: Metrics by stage name, from :func:`read_run`.
        metric: ``"return"`` or ``"success"`` (columns ``train_<metric>`` and ``eval_<metric>``).
        ylabel: Label of the y axes.
        path: PNG file to write.
        ylim: Limits of the y axes (default: fitted to the data).

    Returns:
        ``path``.
    """
    fig = Figure(figsize=(8.0, 6.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    offsets = _stage_offsets(stages)
    for ax, split, title in zip(axes, ("train", "eval"), ("Train", "Eval"), strict=True):
        for stage, metrics in stages.items():
            label, color = STYLE[stage]
            curve = metrics.curve(f"{split}_{metric}", offset=offsets[stage])
            _draw(ax, curve, color, label, dashed=split == "train")
        for stage in STAGE_ORDER[1:]:
            if stage in offsets:
                ax.axvline(offsets[stage], color="black", linestyle=":", linewidth=0.8)
        ax.set_title(title)
        ax.set_ylabel(ylabel)
        if ylim is not None:
            ax.set_ylim(*ylim)
        ax.grid(alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            rank = [label for label, _ in STYLE.values()]
            order = sorted(range(len(labels)), key=lambda i: rank.index(labels[i]))
            ax.legend([handles[i] for i in order], [labels[i] for i in order], loc="best", fontsize="small")
        else:
            ax.text(
                0.5, 0.5, "nothing measured", transform=ax.transAxes, ha="center", va="center", color="gray"
            )
    axes[-1].set_xlabel("env steps per member")
    axes[-1].set_xlim(left=0.0)
    axes[-1].xaxis.set_major_formatter(EngFormatter(sep=" "))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def _stage_offsets(stages: dict[str, StageMetrics]) -> dict[str, float]:
    offsets, offset = {}, 0.0
    for stage in STAGE_ORDER:
        if stage in stages:
            offsets[stage] = offset
            offset += stages[stage].env_steps_per_member
    offsets["baseline"] = 0.0
    return offsets


def plot_diagnostics(stages: dict[str, StageMetrics], *, path: Path) -> Path | None:
    """Write the episode diagnostics of every stage (``None`` when no stage has them).

    One panel per diagnostic some stage measured, and one of stage 1's cleared rate by gap size
    where it has those columns.

    Args:
        stages: Metrics by stage name, from :func:`read_run`.
        path: PNG file to write.
    """
    measured = [
        (name, label, ylim)
        for name, label, ylim in DIAGNOSTICS
        if any(name in m.columns and np.isfinite(m.columns[name]).any() for m in stages.values())
    ]
    first = stages.get("1")
    sizes = sorted(
        name
        for name, values in (first.columns if first else {}).items()
        if name.startswith(GAP_SIZE_PREFIX) and np.isfinite(values).any()
    )
    panels = len(measured) + bool(sizes)
    if not panels:
        return None
    offsets = _stage_offsets(stages)
    rows = math.ceil(panels / 2)
    fig = Figure(figsize=(10.0, 2.2 * rows + 1.0), layout="constrained")
    axes = fig.subplots(rows, 2, sharex=True, squeeze=False).ravel()
    for ax, (name, label, ylim) in zip(axes, measured, strict=False):
        for stage, metrics in stages.items():
            if name in metrics.columns:
                stage_label, color = STYLE[stage]
                _draw(ax, metrics.curve(name, offset=offsets[stage]), color, stage_label, dashed=False)
        ax.set_title(label, fontsize="medium")
        if ylim is not None:
            ax.set_ylim(*ylim)
        else:
            _widen_if_flat(ax)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    if sizes:
        by_size = axes[len(measured)]
        for i, name in enumerate(sizes):
            curve = first.curve(name, offset=offsets["1"])
            label = f"gap >= {name.removeprefix('cleared_')} m"
            by_size.plot(curve.steps, curve.mean, "-o", color=f"C{i}", markersize=3, label=label)
        by_size.set_title("cleared, stage 1, by gap size", fontsize="medium")
        by_size.set_ylim(-0.05, 1.05)
        by_size.grid(alpha=0.3)
        by_size.legend(loc="best", fontsize="small")
    _finish_grid(axes, panels)
    fig.suptitle("Training episodes: population mean, band from the worst to the best member")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def _widen_if_flat(ax) -> None:
    """Give a constant series (a fixed gap size, in float32) a 10 % band instead of its rounding noise."""
    lo, hi = ax.dataLim.intervaly
    if np.isfinite(lo) and np.isfinite(hi) and hi - lo <= 1e-6 * max(1.0, abs(hi)):
        half = 0.05 * max(abs(hi), 1e-3)
        ax.set_ylim(lo - half, hi + half)


def _finish_grid(axes, panels: int) -> None:
    """Hide a grid's unused axes and label the x axis under the last panel of each column."""
    for ax in axes[panels:]:
        ax.axis("off")
    for ax in axes[max(0, panels - 2) : panels]:
        ax.set_xlabel("env steps per member")
        ax.xaxis.set_tick_params(labelbottom=True)
    for ax in axes[:panels]:
        ax.xaxis.set_major_formatter(EngFormatter(sep=" "))


def plot_learning(stages: dict[str, StageMetrics], *, path: Path) -> Path | None:
    """Write the learner's figures of every stage, one line per member (``None`` when no stage has them).

    Args:
        stages: Metrics by stage name, from :func:`read_run`.
        path: PNG file to write.
    """
    measured = [
        (name, label, log)
        for name, label, log in LEARNING
        if any(name in m.columns and np.isfinite(m.columns[name]).any() for m in stages.values())
    ]
    if not measured:
        return None
    offsets = _stage_offsets(stages)
    fig = Figure(figsize=(10.0, 2.2 * math.ceil(len(measured) / 2) + 1.0), layout="constrained")
    axes = fig.subplots(math.ceil(len(measured) / 2), 2, sharex=True, squeeze=False).ravel()
    for ax, (name, label, log) in zip(axes, measured, strict=False):
        positive = True
        for stage, metrics in stages.items():
            if name not in metrics.columns:
                continue
            stage_label, color = STYLE[stage]
            for i, (steps, values) in enumerate(metrics.member_curves(name, offset=offsets[stage]).values()):
                legend = stage_label if i == 0 else None
                ax.plot(steps, values, "-o", color=color, alpha=0.7, linewidth=1, markersize=2, label=legend)
                positive &= bool((values > 0).all())
        for stage in STAGE_ORDER[1:]:
            if stage in offsets:
                ax.axvline(offsets[stage], color="black", linestyle=":", linewidth=0.8)
        ax.set_title(label, fontsize="medium")
        if log and positive:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    _finish_grid(axes, len(measured))
    fig.suptitle("Learner per iteration: one line per member")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def seed_curve(curves: list[Curve]) -> Curve:
    """The curve over seeds: each seed's population mean, taken at the first seed's env steps.

    The other seeds' means are interpolated linearly in env steps (each seed's own points span
    the same stage); the result's mean, low and high are the mean, the least and the most over the
    seeds. Seeds that measured nothing are left out.
    """
    curves = [c for c in curves if c.steps.size]
    if not curves:
        return Curve(*(np.empty(0) for _ in range(4)))
    steps = curves[0].steps
    values = np.stack([np.interp(steps, c.steps, c.mean) for c in curves])
    return Curve(steps=steps, mean=values.mean(0), low=values.min(0), high=values.max(0))


def plot_seeds(
    runs: list[dict[str, StageMetrics]],
    metric: str,
    *,
    ylabel: str,
    path: Path,
    ylim: tuple[float, float] | None = None,
) -> Path:
    """Write the paper's figure of ``metric`` over seeds: training (top), evaluation (bottom).

    Args:
        runs: Each seed's metrics by stage name (:func:`read_run`); the stages of the first run
            are drawn, each with the seeds that have it.
        metric: ``"return"`` or ``"success"``.
        ylabel: Label of the y axes.
        path: PNG file to write.
        ylim: Limits of the y axes (default: fitted to the data).

    Returns:
        ``path``.
    """
    fig = Figure(figsize=(8.0, 6.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    offsets = [_stage_offsets(run) for run in runs]
    for ax, split, title in zip(axes, ("train", "eval"), ("Train", "Eval"), strict=True):
        for stage in runs[0]:
            label, color = STYLE[stage]
            curves = [
                run[stage].curve(f"{split}_{metric}", offset=offset[stage])
                for run, offset in zip(runs, offsets, strict=True)
                if stage in run
            ]
            _draw(ax, seed_curve(curves), color, f"{label} ({len(curves)} seeds)", dashed=split == "train")
        for stage in STAGE_ORDER[1:]:
            if stage in offsets[0]:
                ax.axvline(offsets[0][stage], color="black", linestyle=":", linewidth=0.8)
        ax.set_title(f"{title}: mean over the seeds, band from the lowest to the highest")
        ax.set_ylabel(ylabel)
        if ylim is not None:
            ax.set_ylim(*ylim)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("env steps per member")
    axes[-1].set_xlim(left=0.0)
    axes[-1].xaxis.set_major_formatter(EngFormatter(sep=" "))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def plot_run(run_dir: Path, out: Path | None = None, *, replicates: tuple[Path, ...] = ()) -> list[Path]:
    """Write the learning-curve figures of a run directory.

    The figures are ``returns.png``, ``success.png`` and, where measured, ``diagnostics.png`` and
    ``learning.png``.

    Args:
        run_dir: Directory with ``stage_<s>/metrics.csv`` files.
        out: Output directory (default ``run_dir / "plots"``).
        replicates: Run directories of the same run at other seeds: also draw the figures over
            the seeds (:func:`plot_seeds`).

    Returns:
        The PNG files written.

    Raises:
        ValueError: No stage results in ``run_dir``, or unreadable metrics.
    """
    stages = read_run(run_dir)
    out = run_dir / "plots" if out is None else out
    paths = [
        plot_metric(stages, "return", ylabel="return", path=out / "returns.png"),
        plot_metric(stages, "success", ylabel="success rate", path=out / "success.png", ylim=(-0.05, 1.05)),
    ]
    optional = (
        plot_diagnostics(stages, path=out / "diagnostics.png"),
        plot_learning(stages, path=out / "learning.png"),
    )
    if replicates:
        runs = [stages, *(read_run(path) for path in replicates)]
        paths += [
            plot_seeds(runs, "return", ylabel="return", path=out / "seeds_returns.png"),
            plot_seeds(
                runs, "success", ylabel="success rate", path=out / "seeds_success.png", ylim=(-0.05, 1.05)
            ),
        ]
    return [*paths, *(path for path in optional if path is not None)]


@dataclasses.dataclass(kw_only=True)
class PlotArgs:
    """Options of the learning-curve plots."""

    run_dir: tyro.conf.Positional[Path]
    """Run directory with stage_<s>/metrics.csv files."""
    out: Path | None = None
    """Output directory (default: RUN_DIR/plots)."""
    replicates: tuple[Path, ...] = ()
    """Run directories of the same run at other seeds: also draw the paper's figure over the seeds
    (seeds_returns.png, seeds_success.png)."""


def main(argv: list[str] | None = None) -> None:
    """Command line: draw the learning curves of a run directory and print the files written."""
    args = tyro.cli(PlotArgs, args=argv, description=__doc__.split("\n\n")[0])
    with exit_on_error(catch=INPUT_ERRORS):
        paths = plot_run(args.run_dir, args.out, replicates=args.replicates)
    for path in paths:
        print(path)


if __name__ == "__main__":
    main()
