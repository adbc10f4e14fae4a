"""The whole method in one command: from nothing to an evaluated stage 3, for a registered task.

Example::

    python -m train.jump --task gap --seed 3 --run-dir results/jump/gap_seed3
    python -m train.jump --task hurdle --seed 4 --run-dir results/jump/hurdle_seed4
    python -m train.jump --task gap --seed 3 --dry-run          # print the steps' commands
    python -m train.jump --task gap --seed 0 --program shipped --baseline   # the mentor's A/B
    python -m train.jump --task gap --seed 0 --program shipped --baseline --algo ars   # ... with ARS
    python -m train.jump --task gap --seed 0 --program shipped --stage-friction 0.4 1.0   # on every floor

The task (:data:`train.jump_tasks.TASKS`: ``gap``, ``hurdle``) declares the plan: the gait search,
the leap searches in order, stages 1-3 over the last program, the evaluation and the analysis
(:mod:`train.jump_tasks`). Each step writes ``RUN_DIR/<step>/`` (the stages ``RUN_DIR/stage_<s>/``);
run again, the command skips the steps that finished, resumes the one that was cut short and runs
the rest (:func:`train.plan.run_plan`), and at the end prints every step's env steps, wall time
and rates, which ``RUN_DIR/plan.json`` records.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Literal

import tyro

from agile_newton.task import CourseName
from train.errors import exit_on_error
from train.jump_tasks import TASKS
from train.plan import run_plan

TaskName = Literal["gap", "hurdle"]


@dataclasses.dataclass(kw_only=True)
class JumpArgs:
    """Options of the whole method."""

    task: TaskName = "gap"
    """Registered task (:data:`train.jump_tasks.TASKS`)."""
    seed: int = 0
    """Seed of the run; every step's seed is derived from it."""
    run_dir: Path | None = None
    """Run directory (default: runs/jump/<task>_seed<seed>)."""
    gap_size: float | None = None
    """Gap size [m] instead of the task's (0.9 m; the hurdle course's gap around its hurdle 0.45 m)."""
    course: CourseName | None = None
    """Course instead of the task's."""
    leap_algorithm: Literal["cem", "cma"] = "cem"
    """Algorithm of the leap searches (``train.leap_search --algorithm``); the gait search's is CEM."""
    flight_bonus: float = 0.0
    """Score per second of a start's longest flight in every leap search (``train.leap_search
    --flight-bonus``) [m/s]; 0: none, as the plan."""
    algo: Literal["ppo", "ars"] = "ppo"
    """The stages' learner (``train.stage --algo``; :data:`train.jump_tasks.LEARNERS`)."""
    program: str | None = None
    """Train the stages over this leap program file instead of searching one (``shipped``: the
    task's program shipped in ``results/``, that of its stages there); the run starts at stage 1."""
    stage_friction: tuple[float, float] | None = None
    """Train the stages (and the baseline) on floors of friction U(LOW, HIGH) per env
    (``train.stage --randomization.friction``, e.g. ``0.4 1.0``); default: the simulation's floor
    (friction 0.5), as the paper."""
    action_std: float | None = None
    """PPO's action std in every stage (``--ppo.init-noise-std``) instead of 0.01
    (:data:`train.jump_tasks.LEARNERS`)."""
    baseline: bool = False
    """Also train and evaluate the baseline (no mentor, random gap starts from the start) over the
    same program at the stages' env steps: the mentor's A/B."""
    dry_run: bool = False
    """Print the steps' commands and run nothing."""
    stop_after: str | None = None
    """End after this step (e.g. ``gait``); run again without it to go on."""


def _shipped(path: Path) -> Path:
    """``path`` relative to the working directory where it lies under it (as the commands record it)."""
    try:
        return path.relative_to(Path.cwd().resolve())
    except ValueError:
        return path


def main(argv: list[str] | None = None) -> None:
    """Command line: run, or resume, a task's plan in a run directory."""
    args = tyro.cli(JumpArgs, args=argv, description=__doc__.split("\n\n")[0])
    if sorted(TASKS) != sorted(TaskName.__args__):
        raise AssertionError(f"--task choices {TaskName.__args__} do not match the registry {sorted(TASKS)}")
    task = TASKS[args.task]
    run_dir = args.run_dir or Path("runs/jump") / f"{args.task}_seed{args.seed}"
    header = {"task": args.task, "seed": args.seed, "gap_size": args.gap_size, "course": args.course}
    if args.leap_algorithm != "cem":  # the runs before these options recorded none
        header["leap_algorithm"] = args.leap_algorithm
    if args.flight_bonus:
        header["flight_bonus"] = args.flight_bonus
    if args.algo != "ppo":
        header["algo"] = args.algo
    program = _shipped(task.shipped_program) if args.program == "shipped" else args.program
    if program is not None:
        header["program"] = str(program)
    if args.baseline:
        header["baseline"] = True
    if args.stage_friction is not None:
        header["stage_friction"] = list(args.stage_friction)
    if args.action_std is not None:
        header["action_std"] = args.action_std
    with exit_on_error(catch=(ValueError, RuntimeError)):
        steps = task.plan(
            seed=args.seed,
            gap_size=args.gap_size,
            course=args.course,
            leap_algorithm=args.leap_algorithm,
            flight_bonus=args.flight_bonus,
            algo=args.algo,
            program=None if program is None else Path(program),
            baseline=args.baseline,
            stage_friction=args.stage_friction,
            action_std=args.action_std,
        )
        run_plan(steps, run_dir, header=header, dry_run=args.dry_run, stop_after=args.stop_after)


if __name__ == "__main__":
    sys.exit(main())
