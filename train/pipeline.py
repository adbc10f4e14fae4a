"""Train the whole mentor pipeline (the paper's Algorithm 1): stages 1, 2 and 3 in one run directory.

Example::

    python -m train.pipeline cpu --run-dir runs/gap
    python -m train.pipeline cpu --run-dir runs/gap --resume
    python -m train.pipeline smoke --run-dir runs/try --baseline
    python -m train.pipeline gpu --device cuda:0 --run-dir runs/paper

Each stage is one :func:`train.stage.run_stage` call writing ``RUN_DIR/stage_<s>/``, the same as
``python -m train.stage --stage <s>`` with the stage's population and iterations: stage 1 trains
a population with random mentors, stages 2 and 3 warm-start every member from the previous
stage's best policy and mentor. ``--baseline`` then trains the single-stage baseline (PPO, no
mentor) in ``RUN_DIR/stage_baseline/`` for at least as many env steps per member as one member's
way through the three stages took (the x axis of the paper's learning curves).

``--leap-program FILE`` trains every stage over a leap program file of ``train.leap_search``
(:func:`train.stage_options.with_leap_program`); ``--leap-program shipped`` over the course's
program as ``train.stage`` does by default. The pipeline's own default is none: the plain PMTG of
the paper, which its presets reproduce (``results/gap_cpu``).

``--resume`` keeps the stages that finished (they hold a ``summary.json``), continues an
interrupted one from its ``last.pt`` and runs the rest; it refuses options that differ from the
ones the run's stages were trained with (``--workers`` and ``--ray-address`` may change, and the
iterations of the stage that was interrupted may grow). ``RUN_DIR/summary.json`` collects the
stage summaries.

Presets (the first argument; every option can be overridden after it): ``cpu`` (the defaults)
is the run reported in the README, hours on a 2-core CPU; ``smoke`` finishes in minutes;
``gpu`` has the paper's population sizes 90 / 30 / 30 and a longer budget.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Literal

import tyro
import warp as wp

from agile_newton.errors import OptionError
from agile_newton.learn import Algorithm
from agile_newton.task import Stage
from train import checkpoint, run_lock
from train.errors import exit_on_error
from train.search import SearchConfig
from train.stage import run_stage
from train.stage_options import RunOptions, StageArgs, validate, with_leap_program
from train.stage_resume import check_same_run, recorded_options

STAGES: tuple[Stage, Stage, Stage] = ("1", "2", "3")
"""The stages of the pipeline, in order."""


@dataclasses.dataclass(kw_only=True)
class PipelineArgs(RunOptions):
    """Options of the three-stage pipeline and its baseline."""

    run_dir: Path = Path("runs/pipeline")
    """Directory of this run; stage s writes RUN_DIR/stage_<s>/."""
    algo: Algorithm = "ppo"
    """Learning algorithm of stages 1 to 3 (the baseline always trains with PPO)."""
    population: tuple[int, int, int] = (4, 2, 2)
    """Members of stages 1, 2 and 3 (paper: 90, 30, 30)."""
    iterations: tuple[int, int, int] = (200, 40, 40)
    """Training iterations of stages 1, 2 and 3."""
    envs_per_member: int = 128
    """Parallel envs of every member in every stage (ARS: 2 x ars.num-directions)."""
    baseline: bool = True
    """Also train the baseline without a mentor, with the stages' env steps per member."""
    baseline_population: int = 1
    """Members of the baseline."""
    eval_envs_per_member: int = 16
    """Evaluation episodes per member on the end state of the stage's curriculum."""
    eval_every: int = 40
    """Also evaluate every N iterations for the learning curves (0: only at the end of a stage)."""
    leap_program: Literal["shipped"] | Path | None = None
    """A leap program file to train every stage over (as train.stage's --leap-program). None (the
    pipeline's default): the plain PMTG gait of the paper, as the presets' runs (results/gap_cpu).
    shipped: as train.stage resolves it for the run's stage 1 (the program its config.json records,
    else the course's registered program; none with --pmtg.* options)."""


PRESETS: dict[str, tuple[str, PipelineArgs]] = {
    "cpu": (
        "The settings of the CPU run in the README (hours on 2 cores): populations 4 / 2 / 2 "
        "of 128 envs, 200 / 40 / 40 iterations, the baseline with 1 member, 2 workers.",
        PipelineArgs(workers=2),
    ),
    "smoke": (
        "A few minutes on a CPU, to try the pipeline: populations 4 / 2 / 2 of 8 envs, "
        "4 iterations per stage.",
        PipelineArgs(
            iterations=(4, 4, 4),
            envs_per_member=8,
            baseline=False,
            baseline_population=2,
            eval_envs_per_member=4,
            eval_every=0,
        ),
    ),
    "gpu": (
        "The paper's populations 90 / 30 / 30 of 32 envs, 300 iterations per stage, curves every 10.",
        PipelineArgs(
            population=(90, 30, 30),
            iterations=(300, 300, 300),
            envs_per_member=32,
            baseline=True,
            baseline_population=30,
            device="cuda:0",
            eval_envs_per_member=16,
            eval_every=10,
        ),
    ),
}
"""Named defaults of the command line; the first argument picks one."""


def _stage_args(
    args: PipelineArgs, stage: Stage, *, algo: Algorithm, population: int, iterations: int
) -> StageArgs:
    shared = {f.name: getattr(args, f.name) for f in dataclasses.fields(RunOptions)}
    shared["resume"] = False
    shared["workers"] = min(args.workers, population)
    if stage != "1":  # the mentor search is stage 1's; later stages keep its best mentor
        shared["search"] = SearchConfig()
    return StageArgs(
        **shared,
        stage=stage,
        algo=algo,
        num_envs=population * args.envs_per_member,
        population=population,
        iterations=iterations,
    )


def stage_args(args: PipelineArgs, stage: Stage) -> StageArgs:
    """The options of stage ``"1"``, ``"2"`` or ``"3"`` of the pipeline (with ``resume`` off)."""
    index = STAGES.index(stage)
    return _stage_args(
        args, stage, algo=args.algo, population=args.population[index], iterations=args.iterations[index]
    )


def baseline_args(args: PipelineArgs, *, iterations: int) -> StageArgs:
    """The options of the baseline (PPO, with ``resume`` off); see :func:`baseline_iterations`."""
    return _stage_args(
        args, "baseline", algo="ppo", population=args.baseline_population, iterations=iterations
    )


def baseline_iterations(summaries: list[dict], *, steps_per_iteration: int) -> int:
    """PPO iterations that give each baseline member at least the stages' env steps per member.

    Args:
        summaries: Summaries of the stages (``env_steps`` over the population, ``population``).
        steps_per_iteration: Env steps of one baseline member per iteration
            (``num_steps_per_env * envs_per_member``).

    Returns:
        The number of baseline iterations (at least 1).
    """
    per_member = sum(s["env_steps"] / s["population"] for s in summaries)
    return max(1, math.ceil(per_member / steps_per_iteration))


def validate_pipeline(args: PipelineArgs) -> None:
    """Raise :class:`~agile_newton.errors.OptionError` for options that cannot work, before any training."""
    for name, values in (("population", args.population), ("iterations", args.iterations)):
        if min(values) <= 0:
            raise OptionError(f"--{name} must be positive for every stage, got {' '.join(map(str, values))}")
    for name, value in (
        ("envs-per-member", args.envs_per_member),
        ("baseline-population", args.baseline_population),
    ):
        if value <= 0:
            raise OptionError(f"--{name} must be positive, got {value}")
    for stage in STAGES:
        validate(stage_args(args, stage))
    if args.baseline:
        validate(baseline_args(args, iterations=1))


def _load_summary(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise checkpoint.CheckpointError(f"stage summary {path} is unreadable ({exc})") from exc


def _run_or_keep(stage: StageArgs, *, resume: bool) -> dict:
    """Run one stage, or with ``resume`` keep a finished one and continue an interrupted one."""
    summary_path = stage.stage_dir / "summary.json"
    if resume and summary_path.is_file():
        summary = _load_summary(summary_path)
        config_path = stage.stage_dir / "config.json"
        check_same_run(recorded_options(config_path), stage, where=config_path, extend=False)
        return summary
    return run_stage(dataclasses.replace(stage, resume=resume and (stage.stage_dir / "last.pt").is_file()))


def run_pipeline(args: PipelineArgs) -> dict[str, dict]:
    """Train stages 1, 2 and 3 (and the baseline) in ``args.run_dir``.

    Args:
        args: Pipeline options.

    Returns:
        The summary of every stage by name (``"1"``, ``"2"``, ``"3"``, ``"baseline"``), also
        written to ``RUN_DIR/summary.json``.

    The run directory is held exclusively meanwhile (:func:`train.run_lock.hold_run`).

    A ``--leap-program`` file is read into the PMTG settings of every stage first
    (:func:`~train.stage_options.with_leap_program`).

    Raises:
        ValueError: Unusable options (a missing or bad ``--leap-program`` file among them), or a
            run directory with results and no ``resume``.
        checkpoint.CheckpointError: A stage result or checkpoint is missing or unreadable.
        RunLockedError: Another process trains in the run directory.
        RunStopped: A stage stopped part-way (a failed save, a lost worker).
    """
    args = with_leap_program(args)
    validate_pipeline(args)
    with run_lock.hold_run(args.run_dir):
        summaries = {stage: _run_or_keep(stage_args(args, stage), resume=args.resume) for stage in STAGES}
        if args.baseline:
            per_iteration = args.ppo.num_steps_per_env * args.envs_per_member
            iterations = baseline_iterations(list(summaries.values()), steps_per_iteration=per_iteration)
            baseline = baseline_args(args, iterations=iterations)
            summaries["baseline"] = _run_or_keep(baseline, resume=args.resume)
        checkpoint.save_json(summaries, args.run_dir / "summary.json")
    return summaries


def main(argv: list[str] | None = None) -> None:
    """Command line: train stages 1 to 3 (and ``--baseline``) in one run directory; print each summary."""
    args = tyro.extras.overridable_config_cli(PRESETS, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    with exit_on_error(resume="train.pipeline", argv=argv):
        summaries = run_pipeline(args)
    for stage, summary in summaries.items():
        print(
            f"stage {stage}: best member {summary['best_member']} eval return "
            f"{summary['best_eval_return']:.3f}, {summary['env_steps']} env steps "
            f"({summary['population']} members x {summary['iterations']} iterations)"
        )
    print(f"results in {args.run_dir}")


if __name__ == "__main__":
    main()
