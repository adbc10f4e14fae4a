"""The paper's analysis of a trained policy: trajectories, motor data, flight phase, cost of transport.

Example::

    python -m train.analyze --checkpoint runs/gap --out-dir analysis/gap
    python -m train.analyze --checkpoint runs/gap --hurdle runs/hurdle --out-dir analysis/both

Runs one episode per gap start (default 2.15, 2.75 and 3.05 m, as in the paper's figure), plus
one on the hurdle course with ``--hurdle``, and writes to ``--out-dir``:

* ``trajectories.png``: centre of mass and feet in the x-z plane, course drawn;
* ``motors.png``: for the ``--motors-gap-start`` episode, forward speed and CoM height, torque,
  joint speed and mechanical power of the 12 motors, and the cost of transport over time, with
  the flight phases shaded;
* ``summary.json``: the figures the paper quotes (also printed).

The quantities (centre of mass, contact within ``--contact-threshold``, flight, cost of
transport) are defined in :mod:`agile_newton.analysis`; :mod:`train.figures` draws the figures.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import tyro

from agile_newton.analysis import (
    COT_SPEED_THRESHOLD,
    EpisodeAnalysis,
    RobotGeometry,
    analyze_episode,
    episode_summary,
)
from agile_newton.course import GAP_SIZE
from agile_newton.episode_record import EpisodeRecord
from agile_newton.feet import FOOT_CONTACT_CLEARANCE
from agile_newton.task import CourseName, TaskConfig
from train import checkpoint as ckpt
from train.errors import INPUT_ERRORS, exit_on_error
from train.evaluation_task import EpisodeOptions, evaluation_task
from train.figures import plot_motors, plot_trajectories
from train.record import record_episode
from train.stage_result import PolicyCheckpoint, load_checkpoint

if TYPE_CHECKING:
    from agile_newton.env import MentorEnv

PAPER = {
    "peak_forward_speed": "about 3.2 m/s",
    "mean_motor_torque_range": "0 to 7 N m",
    "max_motor_torque": "below 13 N m",
    "cot_range": "0 to 3 once v > 1 m/s",
    "longest_flight": "about 0.15 s (1.55-1.70 s), power near 0",
    "com_peak_height_over_hurdle": "about 0.6 m",
    "front_feet_peak_height": "0.4 m for the gap at 3.05 m",
}
"""The values the paper's analysis quotes, for comparison."""


@dataclasses.dataclass(kw_only=True)
class AnalyzeArgs(EpisodeOptions):
    """Options of an analysis."""

    out_dir: Path = Path("analysis")
    """Directory for the figures and summary.json."""
    gap_starts: tuple[float, ...] = (2.15, 2.75, 3.05)
    """Gap starts of the trajectory episodes [m]."""
    motors_gap_start: float = 2.75
    """Gap start of the episode whose motor data and cost of transport are plotted [m]."""
    hurdle: Path | None = None
    """Checkpoint or run directory of a hurdle-course policy: adds its episode over the hurdle."""
    gap_size: float | None = None
    """Gap size of the gap episodes [m]; default: the course's (0.9 m on the gap course)."""
    hurdle_gap_start: float = 2.5
    """Gap start of the hurdle episode [m]."""
    contact_threshold: float = FOOT_CONTACT_CLEARANCE
    """Largest gap between toe sphere and course surface that counts as contact [m] (the env's)."""


def _task(policy: PolicyCheckpoint, course: CourseName, gap_start: float, args: AnalyzeArgs) -> TaskConfig:
    """The evaluation task of one analysed episode (raises ``ValueError`` for a gap off the course)."""
    gap_size = args.gap_size if args.gap_size is not None and course != "hurdle" else GAP_SIZE[course]
    return evaluation_task(
        args.stage or policy.stage,
        course,
        gap_start=gap_start,
        gap_size=gap_size,
        episode_seconds=args.episode_seconds,
    )


def _episode(
    policy: PolicyCheckpoint, course: CourseName, gap_start: float, args: AnalyzeArgs
) -> tuple[EpisodeRecord, MentorEnv]:
    task = _task(policy, course, gap_start, args)
    return record_episode(
        policy, task, device=args.device, seed=args.seed, desc=f"{course} episode, gap at {gap_start:g} m"
    )


def analyze(args: AnalyzeArgs) -> dict:
    """Run the episodes, write the figures and ``summary.json``; return the summary.

    Raises:
        ValueError: Bad options.
        CheckpointError: Missing or unreadable checkpoint.
    """
    if not args.gap_starts:
        raise ValueError("--gap-starts needs at least one value")
    if not args.contact_threshold >= 0.0:
        raise ValueError(f"--contact-threshold must be non-negative, got {args.contact_threshold}")
    policy = load_checkpoint(args.checkpoint, stage=args.stage, member=args.member)
    course = args.course or policy.course
    starts = list(args.gap_starts)
    if not any(abs(g - args.motors_gap_start) < 1e-9 for g in starts):
        starts.append(args.motors_gap_start)
    for g in starts:
        _task(policy, course, g, args)  # every gap checked before any episode runs
    hurdle_policy = None
    if args.hurdle is not None:
        hurdle_policy = load_checkpoint(args.hurdle, stage=args.stage)
        _task(hurdle_policy, "hurdle", args.hurdle_gap_start, args)
    args.out_dir.mkdir(parents=True, exist_ok=True)

    # (policy, course, gap start, shown in the trajectory figure)
    runs = [(policy, course, g, i < len(args.gap_starts)) for i, g in enumerate(starts)]
    if hurdle_policy is not None:
        runs.append((hurdle_policy, "hurdle", args.hurdle_gap_start, True))
    robot = None
    analyses: list[EpisodeAnalysis] = []
    for p, c, g, _ in runs:
        record, env = _episode(p, c, g, args)
        if robot is None:
            robot = RobotGeometry.from_model(env.sim.model, env.sim.bodies_per_env)
        analyses.append(analyze_episode(record, robot, contact_threshold=args.contact_threshold))

    motors = analyses[next(i for i, g in enumerate(starts) if abs(g - args.motors_gap_start) < 1e-9)]
    trajectories = [a for a, run in zip(analyses, runs, strict=True) if run[3]]
    plot_trajectories(trajectories, robot, args.out_dir / "trajectories.png")
    plot_motors(motors, robot, args.out_dir / "motors.png")
    summary = {
        "checkpoint": str(policy.path),
        "hurdle_checkpoint": None if hurdle_policy is None else str(hurdle_policy.path),
        "stage": args.stage or policy.stage,
        "contact_threshold": args.contact_threshold,
        "cot_speed_threshold": COT_SPEED_THRESHOLD,
        "robot_mass": robot.mass,
        "motors": episode_summary(motors, robot),
        "episodes": [episode_summary(a, robot) for a in trajectories],
        "paper": PAPER,
    }
    ckpt.save_json(summary, args.out_dir / "summary.json")
    return summary


def _fmt(value, unit: str = "", digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        return f"{value[0]:.{digits}f} to {value[1]:.{digits}f}{unit}"
    return f"{value:.{digits}f}{unit}"


def format_summary(summary: dict) -> str:
    """The summary as printable tables: the motor episode against the paper, then every episode."""
    m = summary["motors"]
    flight = m["longest_flight"]
    hurdles = [e for e in summary["episodes"] if e["hurdle_height"] > 0]
    rows = [
        ("peak forward speed", _fmt(m["peak_forward_speed"], " m/s"), PAPER["peak_forward_speed"]),
        ("mean motor torque", _fmt(m["mean_motor_torque_range"], " N m"), PAPER["mean_motor_torque_range"]),
        ("max motor torque", _fmt(m["max_motor_torque"], " N m"), PAPER["max_motor_torque"]),
        ("cost of transport", _fmt(m["cot_range"]), PAPER["cot_range"]),
        (
            "longest flight",
            "-"
            if flight is None
            else f"{flight['duration']:.2f} s ({flight['start']:.2f}-{flight['end']:.2f} s), "
            f"{flight['mean_positive_power']:.0f} W",
            PAPER["longest_flight"],
        ),
        (
            "CoM peak over hurdle",
            _fmt(hurdles[0]["com_peak_height_over_gap"] if hurdles else None, " m"),
            PAPER["com_peak_height_over_hurdle"],
        ),
    ]
    lines = [
        f"motor episode: {m['course']} course, gap at {m['gap_start']:g} m, {m['outcome']}, "
        f"{m['duration']:.2f} s"
    ]
    width = max(len(r[0]) for r in rows)
    vwidth = max(len(r[1]) for r in rows)
    lines += [f"  {'':<{width}}  {'this policy':<{vwidth}}  paper"]
    lines += [f"  {name:<{width}}  {value:<{vwidth}}  {paper}" for name, value, paper in rows]
    lines.append(
        "episodes:  course  gap start  outcome        peak v   CoM peak over gap  front feet peak  flight"
    )
    for e in summary["episodes"]:
        f = e["longest_flight"]
        lines.append(
            f"           {e['course']:<6}  {e['gap_start']:>7.2f} m  {e['outcome']:<13}  "
            f"{e['peak_forward_speed']:4.2f} m/s  {_fmt(e['com_peak_height_over_gap'], ' m'):>17}  "
            f"{e['front_feet_peak_height']:13.2f} m  "
            f"{'-' if f is None else format(f['duration'], '.2f') + ' s'}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Command line: run the analysis episodes, print the summary, write the figures and ``summary.json``."""
    import warp as wp

    args = tyro.cli(AnalyzeArgs, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    with exit_on_error(catch=INPUT_ERRORS):
        summary = analyze(args)
    print(format_summary(summary))
    written = (args.out_dir / name for name in ("trajectories.png", "motors.png", "summary.json"))
    print("wrote " + ", ".join(str(path) for path in written))


if __name__ == "__main__":
    main()
