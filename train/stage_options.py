"""The options of a training stage and of the pipeline, their checks, and the task they describe.

:class:`RunOptions` are the options a stage and the pipeline share, :class:`StageArgs` those of one
stage (``python -m train.stage``). :func:`validate` refuses options that cannot work before any
world is built; :func:`with_leap_program` reads the leap program file of ``--leap-program`` into
the PMTG settings (``shipped``, the default, resolved by :func:`shipped_program`); :func:`stage_task`
is the training task of a stage's options.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Literal, TypeVar

import warp as wp

from agile_newton.errors import OptionError
from agile_newton.learn import Algorithm, ARSConfig, PPOConfig, TrainerConfig
from agile_newton.pmtg import ACTION_DIM, PMTGConfig
from agile_newton.sim import SimConfig
from agile_newton.task import (
    CourseName,
    GapCurriculum,
    GapLevels,
    MentorRanges,
    PhysicsRandomization,
    Stage,
    TaskConfig,
    make_task,
)
from train.leap_search import prior_config
from train.search import SearchConfig
from train.tensorboard_log import Logger, check_logger

PREVIOUS_STAGE: dict[str, str] = {"2": "1", "3": "2"}
"""The stage each later stage starts from (its ``best.pt``)."""
SHIPPED = "shipped"
"""``--leap-program shipped``: the program of the run a stage continues, else the course's
registered one (:func:`shipped_program`)."""


@dataclasses.dataclass(kw_only=True)
class RunOptions:
    """Options shared by a single stage and the whole pipeline."""

    course: CourseName = "gap"
    """Course: gap (0.9 m) or hurdle (0.2 m hurdle in a 0.45 m gap)."""
    device: str = "cpu"
    """Device for simulation and learning: cpu or cuda:N."""
    seed: int = 0
    """Seed of mentors, initialisation, exploration and course draws."""
    run_dir: Path = Path("runs/default")
    """Directory of this run; stage s writes RUN_DIR/stage_<s>/."""
    resume: bool = False
    """Continue an interrupted run from RUN_DIR/stage_<s>/last.pt (finished stages are kept)."""
    eval_envs_per_member: int = 4
    """Evaluation episodes per member on the end state of the stage's curriculum."""
    eval_every: int = 0
    """Also evaluate every N iterations for the learning curves (0: only at the end of a stage)."""
    mentor_ranges: MentorRanges = MentorRanges()
    """Stage-1 mentor sampling ranges."""
    search: SearchConfig = SearchConfig()
    """Stage-1 mentor search: the paper's random draw, or population-based training."""
    ppo: PPOConfig = dataclasses.field(default_factory=lambda: PPOConfig(num_steps_per_env=24))
    """PPO hyperparameters."""
    ars: ARSConfig = dataclasses.field(default_factory=ARSConfig)
    """ARS hyperparameters."""
    sim: SimConfig = SimConfig()
    """Simulation settings (physics step, contacts, robot inertia, PD, actuator)."""
    pmtg: PMTGConfig = PMTGConfig()
    """Trajectory-generator ranges (the action map)."""
    leap_program: Literal["shipped"] | Path | None = SHIPPED
    """The leap program file to train over (a best.json of train.leap_search, or an --evaluate JSON
    of it): its gait, PMTG ranges and program are the --pmtg.* settings
    (train.leap_search.prior_config), so a zero action runs the leap. None: the plain PMTG gait (and
    the --pmtg.* options). shipped: the program of the run this stage continues, its own config.json
    (a resume, a finished stage given again) or for stages 2 and 3 the previous stage's (none where
    that run recorded none), and in a new run the course's registered program (train.jump_tasks:
    results/paper's 0.9 m program, results/paper_hurdle's hurdle program); with --pmtg.* options or
    --init-from it is none. config.json records the file; a resumed run must give the same one."""
    running_start: float = 0.0
    """Fraction of training episodes that start 0.3-0.8 m before the gap at 0.8-1.5 m/s (a
    start-state curriculum; 0 is the paper's rule). Evaluations always start at rest at x = 0."""
    replay_starts: float = 0.0
    """Fraction of training episodes that start from a state an earlier episode of the same member
    passed through --replay-start-distance before its gap, moved onto the episode's gap (the run-up
    skipped; 0 is the paper's rule). Evaluations always start at rest at x = 0."""
    replay_start_distance: float = 1.0
    """Distance to the near edge [m] at which training episodes store their state for --replay-starts."""
    training_episode_seconds: float | None = None
    """Time limit of training episodes [s]; None keeps the stage task's 4 s (the paper's rule).
    Evaluations always last 4 s."""
    gap_size: float | None = None
    """Final gap size [m]: the gap of stages 2 and 3, the baseline and every stage's evaluation;
    stage 1's curriculum ends at it (the linear one rises from min(0.3, GAP_SIZE), the levels top
    out at it). None: the course's, the paper's 0.9 m (gap) or 0.45 m (hurdle). Stages 2 and 3
    refuse a previous stage trained for another."""
    gap_curriculum: GapCurriculum = "linear"
    """Gaps of training episodes: ``linear``, the paper's schedules over the iterations (stage 1's
    sizes U(0.3, 0.3 -> 0.9 m), stage 2's starts U(2, 2 -> 3 m)), or ``levels``, a level per env
    that moves up when it clears and down when it falls short (``--gap-levels``), of the gap size
    or, with ``--gap-levels.quantity start``, of the gap start. Evaluations take the curriculum's
    last gap (0.9 m) and the stage's final gap starts."""
    gap_levels: GapLevels = GapLevels()
    """Levels of ``--gap-curriculum levels``. Their top is the final gap (``--gap-size``), or with
    ``--gap-levels.quantity start`` the stage's last gap start (3 m in stages 2 and 3)."""
    randomization: PhysicsRandomization = PhysicsRandomization()
    """Contact and mass parameters drawn per training env at each reset, e.g. ``--randomization.friction
    0.4 1.0`` (floors of every friction in the range, robot and course alike); none by default, the
    simulation's. Evaluations keep the simulation's (``train.eval --friction`` evaluates on another)."""
    workers: int = 1
    """Worker processes the population is split over; 1 trains in this process, more start a
    local Ray (one CPU and one torch thread each), or use the cluster of --ray-address."""
    ray_address: str | None = None
    """Address of a running Ray cluster (e.g. ray://head:10001 or auto) to run the workers on."""
    logger: Logger = "csv"
    """Where the metrics go: metrics.csv only (csv), or also TensorBoard event files in
    RUN_DIR/stage_<s>/tensorboard/ (tensorboard; needs the tensorboard package)."""


@dataclasses.dataclass(kw_only=True)
class StageArgs(RunOptions):
    """Options of one training stage."""

    stage: Stage = "1"
    """Stage: 1 (find the mentor), 2 (random gap start), 3 (mentor dropout) or baseline (no mentor)."""
    algo: Algorithm = "ppo"
    """Learning algorithm."""
    num_envs: int = 64
    """Parallel envs in the batched world (for ARS: population x 2 x directions)."""
    population: int = 4
    """Members trained at once; each gets num_envs / population envs (and in stage 1 its own mentor)."""
    iterations: int = 4
    """Training iterations (PPO: one rollout + update; ARS: one random-search step)."""
    init_from: Path | None = None
    """Stage 1 or baseline: start every member from the policy of this stage result (a best.pt
    trained with the same --algo, --sim.* and --pmtg.*, e.g. on the flat track) instead of from
    scratch; stage 1 still draws its mentors."""

    @property
    def stage_dir(self) -> Path:
        """Directory of this stage's results: ``run_dir/stage_<stage>``."""
        return self.run_dir / f"stage_{self.stage}"

    @property
    def trainer_config(self) -> TrainerConfig:
        """The hyperparameters of ``algo``: its option group (``--ppo.*`` or ``--ars.*``)."""
        return getattr(self, self.algo)


Options = TypeVar("Options", bound=RunOptions)


def shipped_program(args: RunOptions, stage: Stage) -> Path | None:
    """The file ``--leap-program shipped`` stands for in stage ``stage`` of ``args``' run (or none).

    With ``--pmtg.*`` options other than the defaults, or ``--init-from``, none. Else the program
    that the stage's own ``config.json`` records, or for stages 2 and 3 the previous stage's (none
    where it records none, or no ``leap_program`` at all: a run from before the option, its settings
    given as ``--pmtg.*`` options). With neither, the course's registered program
    (:attr:`train.jump_tasks.JumpTask.shipped_program`), relative to the working directory where it
    lies under it, as the ``results/`` scripts name their programs.
    """
    if args.pmtg != PMTGConfig() or getattr(args, "init_from", None) is not None:
        return None
    for recorded_stage in (stage, PREVIOUS_STAGE.get(stage)):
        if recorded_stage is None:
            continue
        recorded = _recorded_program(args.run_dir / f"stage_{recorded_stage}" / "config.json")
        if recorded != SHIPPED:
            return recorded
    from train.jump_tasks import TASKS  # the registered tasks are named after their courses

    path = TASKS[args.course].shipped_program
    try:
        return path.relative_to(Path.cwd().resolve())
    except ValueError:
        return path


def _recorded_program(config_path: Path) -> Path | str | None:
    """The program a stage's ``config.json`` records (``None``: none); :data:`SHIPPED` where none is."""
    try:
        recorded = json.loads(config_path.read_text())["args"]
    except (OSError, ValueError, KeyError, TypeError):
        return SHIPPED  # no stage there, or a file the stage's own checks report
    if not isinstance(recorded, dict):
        return SHIPPED
    program = recorded.get("leap_program")
    return Path(program) if isinstance(program, str) else None


def with_leap_program(args: Options) -> Options:
    """``args`` with the PMTG settings of their ``--leap-program`` file (``args`` without one).

    They are :func:`train.leap_search.prior_config`'s: the file's gait, PMTG ranges and leg
    offsets, with its program as :attr:`~agile_newton.pmtg.PMTGConfig.leap`. ``shipped`` is
    resolved first (:func:`shipped_program`; for the pipeline's options, as its stage 1 resolves
    it), so that the options returned name the file, or none.

    Raises:
        OptionError: The file cannot be read, is no leap program file or holds a number that is not
            finite, or ``--pmtg.*`` options other than the file's are given.
    """
    if args.leap_program == SHIPPED:
        stage = args.stage if isinstance(args, StageArgs) else "1"
        args = dataclasses.replace(args, leap_program=shipped_program(args, stage))
    if args.leap_program is None:
        return args
    try:
        pmtg = prior_config(args.leap_program)
    except ValueError as exc:  # a CheckpointError, or a program the PMTG settings refuse
        raise OptionError(f"--leap-program: {exc}") from None
    if args.pmtg not in (PMTGConfig(), pmtg):
        raise OptionError(
            f"--leap-program {args.leap_program} sets the --pmtg.* settings; give no --pmtg.* options with it"
        )
    return dataclasses.replace(args, pmtg=pmtg)


def validate(args: StageArgs) -> None:
    """Raise :class:`~agile_newton.errors.OptionError` (a ``ValueError``) for options that cannot work."""
    if args.num_envs <= 0:
        raise OptionError(f"--num-envs must be positive, got {args.num_envs}")
    if args.population <= 0:
        raise OptionError(f"--population must be positive, got {args.population}")
    if args.num_envs % args.population:
        raise OptionError(f"--population {args.population} does not divide --num-envs {args.num_envs}")
    if args.iterations <= 0:
        raise OptionError(f"--iterations must be positive, got {args.iterations}")
    if args.eval_envs_per_member <= 0:
        raise OptionError(f"--eval-envs-per-member must be positive, got {args.eval_envs_per_member}")
    if args.eval_every < 0:
        raise OptionError(f"--eval-every must be >= 0, got {args.eval_every}")
    if args.seed < 0:
        raise OptionError(f"--seed must be >= 0, got {args.seed}")
    args.ppo.validate()
    args.ars.validate()
    args.trainer_config.validate_for_env(
        envs_per_member=args.num_envs // args.population, action_dim=ACTION_DIM
    )
    _validate_sim(args.sim)
    try:
        wp.get_device(args.device)
    except (RuntimeError, ValueError, KeyError):
        available = ", ".join(str(d) for d in wp.get_devices())
        raise OptionError(f"--device {args.device!r} is not available (available: {available})") from None
    args.search.validate()
    if args.search.kind == "pbt" and args.stage != "1":
        raise OptionError(
            "--search.kind pbt searches stage-1 mentors; stages 2, 3 and the baseline keep theirs"
        )
    if args.gap_levels.high is not None:
        raise OptionError(
            "--gap-levels.high: the top level is the final gap (set it with --gap-size) or the "
            "stage's last gap start"
        )
    if not 0.0 <= args.replay_starts <= 1.0:
        raise OptionError(f"--replay-starts must be in [0, 1], got {args.replay_starts}")
    if not (math.isfinite(args.replay_start_distance) and args.replay_start_distance > 0.0):
        raise OptionError(f"--replay-start-distance must be positive, got {args.replay_start_distance}")
    try:
        stage_task(args)
    except ValueError as exc:
        given = "" if args.gap_size is None else f" {args.gap_size:g}"
        raise OptionError(f"--gap-size{given}: {exc}") from None
    if not 0.0 <= args.running_start <= 1.0:
        raise OptionError(f"--running-start must be in [0, 1], got {args.running_start}")
    seconds = args.training_episode_seconds
    if seconds is not None and not (math.isfinite(seconds) and seconds > 0.0):
        raise OptionError(f"--training-episode-seconds must be positive, got {seconds}")
    if not 1 <= args.workers <= args.population:
        raise OptionError(
            f"--workers must be between 1 and --population {args.population}, got {args.workers}"
        )
    if args.init_from is not None and args.stage in PREVIOUS_STAGE:
        raise OptionError(
            f"--init-from warm-starts stage 1 or the baseline; stage {args.stage} starts from the "
            f"stage-{PREVIOUS_STAGE[args.stage]} result"
        )
    check_logger(args.logger)


def stage_task(args: StageArgs) -> TaskConfig:
    """The training task of the stage ``args`` describe (the paper's, with these options).

    Raises:
        ValueError: Its gaps do not fit the course (:func:`~agile_newton.task.check_task`).
    """
    return dataclasses.replace(
        make_task(args.stage, args.course, gap_size=args.gap_size),
        running_start=args.running_start,
        replay_starts=args.replay_starts,
        replay_start_distance=args.replay_start_distance,
        training_episode_seconds=args.training_episode_seconds,
        gap_curriculum=args.gap_curriculum,
        gap_levels=args.gap_levels,
        randomization=args.randomization,
    )


def _validate_sim(sim: SimConfig) -> None:
    """The simulation settings A1Sim would reject, as option errors before any world is built."""
    if not (math.isfinite(sim.physics_dt) and sim.physics_dt > 0):
        raise OptionError(f"--sim.physics-dt must be positive, got {sim.physics_dt}")
    for name in ("action_repeat", "njmax", "nconmax"):
        if getattr(sim, name) < 1:
            raise OptionError(f"--sim.{name.replace('_', '-')} must be >= 1, got {getattr(sim, name)}")
    if not (math.isfinite(sim.contact_gap) and sim.contact_gap >= 0):
        raise OptionError(f"--sim.contact-gap must be >= 0, got {sim.contact_gap}")
    for name in ("robot_contact", "course_contact", "actuator"):
        try:
            getattr(sim, name).validate()
        except ValueError as exc:
            raise OptionError(f"--sim.{name.replace('_', '-')}: {exc}") from None


def plain_options(args: RunOptions) -> dict:
    """The options as ``config.json`` holds them (lists for tuples, strings for paths)."""
    return json.loads(json.dumps(dataclasses.asdict(args), default=str))
