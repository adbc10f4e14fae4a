"""Train one stage of the mentor pipeline (the paper's Algorithm 1) for a whole population at once.

Example::

    python -m train.stage --stage 1 --num-envs 64
    python -m train.stage --stage 2 --num-envs 64 --run-dir runs/gap
    python -m train.stage --stage 1 --resume --run-dir runs/gap

Stage 1 draws one mentor per member and trains every member in one batched world. Stages 2
and 3 start every member from the previous stage's best policy with the best mentor fixed.
The baseline trains without a mentor on the final task. ``--init-from PATH`` starts every member
of stage 1 or the baseline from the policy of another stage result (a ``best.pt`` of the same
``--algo``, ``--sim.*`` and ``--pmtg.*``, e.g. one trained on the flat track by
``benchmarks.top_speed``) instead of from scratch. A stage that starts from another policy takes
its mean, critic and normaliser; PPO's action std starts at the stage's own ``--ppo.init-noise-std``.
After training, every member is evaluated on the end state of the stage's curriculum; the best one
becomes the stage result.

Files in ``RUN_DIR/stage_<stage>/``: ``config.json`` (the resolved options), ``metrics.csv``
(per member and iteration, with the iteration's wall time and, for PPO, the update's share
of it in seconds), ``last.pt`` (full trainer state and the options, for ``--resume``), ``best.pt``
(the best member's policy, normaliser, mentor, config, the simulation and PMTG settings, and the
observation layout and action width it was trained for: :func:`train.stage_result.stage_result`) and
``summary.json``. ``config.json``, ``last.pt`` and ``best.pt`` also record the code that wrote
them: its git commit, whether the checkout differed from it, and a hash of the difference
(``"code"``, :func:`train.provenance.code_revision`).

``metrics.csv`` also holds the learner's figures of every iteration
(:data:`train.worker.LEARNING_METRICS`: PPO's learning rate, KL divergence, entropy, losses, clip
fraction, gradient norm and the action std of the TG and of the residual actions; ARS's step size
and noise std; NaN where the learner has none). ``--logger tensorboard`` also writes its columns
to TensorBoard event files in ``RUN_DIR/stage_<stage>/tensorboard/`` (:mod:`train.tensorboard_log`).

``--resume`` continues from ``last.pt`` with the options the run was started with: it refuses
any other option that would change the results (naming it); ``--iterations`` may only grow, and
``--workers``, ``--ray-address`` and ``--logger`` may change. Training stops with an error when a
member's loss or parameters become non-finite; ``last.pt`` then keeps the last finite iteration.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import math
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import tyro
import warp as wp
from tqdm import tqdm

from agile_newton.errors import OptionError
from agile_newton.learn import Algorithm, ARSConfig, PPOConfig, TrainerConfig
from agile_newton.pmtg import ACTION_DIM, PMTGConfig
from agile_newton.sim import EXECUTION_FIELDS, SimConfig
from agile_newton.task import (
    GAP_SIZE_BINS,
    LEVEL_QUANTILES,
    CourseName,
    GapCurriculum,
    GapLevels,
    MentorRanges,
    Stage,
    TaskConfig,
    final_gap_size,
    make_task,
)
from train import checkpoint, run_lock
from train.errors import OutputError, RunStopped, TrainingError, WorkerLostError, exit_on_error
from train.provenance import CODE_KEY, code_revision
from train.search import SearchConfig, plan_exploits, rank_members
from train.stage_result import PolicyCheckpoint, config_from_dict, load_checkpoint, stage_result
from train.tensorboard_log import EVENT_DIR, Logger, TensorBoardLog, check_logger
from train.worker import LEARNING_METRICS, WorkerGroup, WorkerSpec, check_ray_address

PREVIOUS_STAGE: dict[str, str] = {"2": "1", "3": "2"}
RESUME_MAY_CHANGE = ("resume", "workers", "ray_address", "run_dir", "logger") + tuple(
    f"sim.{name}" for name in EXECUTION_FIELDS
)
"""Options a resumed run may give differently: they do not change its results (the settings of
:data:`agile_newton.sim.EXECUTION_FIELDS`: the graph, and the buffer capacities where nothing
overflows them; an episode that does ends as a physics fault)."""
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
    if args.stage == "baseline" and args.algo != "ppo":
        raise OptionError("the baseline trains with PPO (--algo ppo)")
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


def _plain_args(args: RunOptions) -> dict:
    """The options as ``config.json`` holds them (lists for tuples, strings for paths)."""
    return json.loads(json.dumps(dataclasses.asdict(args), default=str))


def _flatten(values: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in values.items():
        if isinstance(value, dict):
            flat |= _flatten(value, f"{prefix}{key}.")
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def check_same_run(saved: dict, args: StageArgs, *, where: Path, extend: bool = True) -> None:
    """Refuse options that differ from the ``saved`` ones (``config.json``'s ``"args"``) of a run.

    An option that the run does not record (one added to this code after the run started) is
    accepted at its default, which is what every option added keeps: the behaviour from before.

    Args:
        saved: The options the run was started with.
        args: The options given now.
        where: The file ``saved`` comes from, for the message.
        extend: Allow a larger ``iterations`` (continuing a stage); otherwise it must be the same.

    Raises:
        CheckpointError: An option differs (the message names it), or ``iterations`` shrank.
    """
    old, new = _flatten(saved), _flatten(_plain_args(args))
    defaults = _flatten(_plain_args(type(args)()))
    for name in sorted(old.keys() | new.keys()):
        if name in RESUME_MAY_CHANGE:
            continue
        before, now = old.get(name, "<not recorded>"), new.get(name, "<not recorded>")
        if before == now or (name not in old and name in defaults and now == defaults[name]):
            continue
        if name == "iterations" and extend and isinstance(before, int) and now > before:
            continue
        if name == "iterations" and extend:
            raise checkpoint.CheckpointError(
                f"--iterations {now} is below the {before} of the run in {where.parent}; "
                "a resumed run may only extend it"
            )
        raise checkpoint.CheckpointError(
            f"{_option(name)} {json.dumps(now)} differs from the run in {where.parent} "
            f"({json.dumps(before)}, {where.name}); resume with the run's options or choose another --run-dir"
        )


def _saved_args(last: dict, out: Path) -> dict:
    if isinstance(last.get("args"), dict):
        return last["args"]
    try:
        config = checkpoint.current_names(json.loads((out / "config.json").read_text()))
        return config["args"]
    except (OSError, ValueError, KeyError, TypeError):
        raise checkpoint.CheckpointError(
            f"--resume: {out} records no readable options (config.json) to check the new ones against"
        ) from None


def _check_finite(state, path: Path) -> None:
    bad = checkpoint.nonfinite_entries(state)
    if bad:
        names = ", ".join(bad[:3]) + (" ..." if len(bad) > 3 else "")
        raise checkpoint.CheckpointError(f"{path}: non-finite parameters ({names}); refusing to use it")


def _warm_start(path: Path, args: StageArgs) -> PolicyCheckpoint:
    """The stage result at ``path`` that every member starts from, checked against these options.

    Raises:
        CheckpointError: It is no usable stage result, or one for another observation layout or
            action width (:func:`~train.stage_result.load_checkpoint`); it was trained with another
            algorithm or other simulation or PMTG settings; or its policy does not fit the
            network of these options (its input width checked first: files of older versions
            record no observation layout).
    """
    from agile_newton.env import MentorEnv

    source = load_checkpoint(path)
    if source.algo != args.algo:
        raise checkpoint.CheckpointError(f"{path} was trained with {source.algo}, not --algo {args.algo}")
    same = {"sim": source.sim.same_physics(args.sim), "pmtg": source.pmtg == args.pmtg}
    for key, equal in same.items():
        if not equal:
            raise checkpoint.CheckpointError(
                f"{path} was trained with other --{key} settings than these; warm-start it with its own"
            )
    mean = source.policy.get("normalizer", {}).get("mean") if isinstance(source.policy, dict) else None
    width = mean.shape[-1] if hasattr(mean, "shape") else None
    if width is not None and width != MentorEnv.obs_dim:
        raise checkpoint.CheckpointError(
            f"{path}: its policy reads {width} observations, this env gives {MentorEnv.obs_dim}"
        )
    source.trainer("cpu", config=args.trainer_config)  # raises if the networks differ
    return source


def _with_own_noise(source: PolicyCheckpoint, args: StageArgs) -> PolicyCheckpoint:
    """``source`` with a PPO policy's action std set to this run's ``--ppo.init-noise-std``.

    A stage that starts from another policy (a warm start, or the previous stage's result) takes
    its mean and critic; its exploration noise is the stage's own option.
    """
    import torch

    if source.algo != "ppo":
        return source
    actor_critic = dict(source.policy["actor_critic"])
    log_std = actor_critic["log_std"]
    std = torch.as_tensor(args.ppo.init_noise_std, dtype=log_std.dtype)
    actor_critic["log_std"] = std.log().expand_as(log_std).clone()
    return dataclasses.replace(source, policy={**source.policy, "actor_critic": actor_critic})


def _previous_result(args: StageArgs) -> PolicyCheckpoint | None:
    previous = PREVIOUS_STAGE.get(args.stage)
    if previous is None:
        return None
    path = args.run_dir / f"stage_{previous}" / "best.pt"
    if not path.is_file():
        raise checkpoint.CheckpointError(
            f"--stage {args.stage} needs the stage-{previous} result {path}; run --stage {previous} first"
        )
    trained_for = _trained_gap_size(path.parent / "config.json")
    final = final_gap_size(stage_task(args))
    if trained_for is not None and not math.isclose(trained_for, final):
        raise checkpoint.CheckpointError(
            f"{path} was trained for a final gap of {trained_for:g} m, not --gap-size {final:g}: "
            "give the stages one --gap-size"
        )
    return _warm_start(path, args)


def _trained_gap_size(config_path: Path) -> float | None:
    """The final gap [m] of the task a stage's ``config.json`` records (``None`` if it records none)."""
    try:
        saved = json.loads(config_path.read_text())["task"]
        return final_gap_size(config_from_dict(TaskConfig, saved, where=f"{config_path}: task"))
    except (OSError, ValueError, KeyError, TypeError, checkpoint.CheckpointError):
        return None


def _initial_mentors(args: StageArgs, previous: PolicyCheckpoint | None) -> np.ndarray:
    if previous is not None:
        return np.asarray(previous.mentor, np.float32)
    return args.mentor_ranges.sample(args.population, np.random.default_rng(args.seed))


def _write_metrics(path: Path, rows: list[dict]) -> None:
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


def _log_metrics(run: _StageRun, rows: list[dict]) -> None:
    """Write ``rows`` to ``metrics.csv`` and, with ``--logger tensorboard``, to the event files."""
    _write_metrics(run.out / "metrics.csv", rows)
    if run.events is not None:
        run.events.write(rows)


def _truncate_log(path: Path, iterations_done: int, fields: tuple[str, ...] = ()) -> None:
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


def _float(x) -> float:
    return float(x) if x is not None and math.isfinite(float(x)) else float("nan")


@dataclasses.dataclass
class _StageRun:
    """State of a stage between setup, the training loop and the finish."""

    out: Path
    group: WorkerGroup
    task: TaskConfig
    """The stage's training task."""
    start_iteration: int
    env_steps: int
    search_returns: list[np.ndarray] = dataclasses.field(default_factory=list)
    """Training returns of the iterations since the last PBT step."""
    search_cleared: list[np.ndarray] = dataclasses.field(default_factory=list)
    """Training cleared-gap rates of the iterations since the last PBT step."""
    saved_iteration: int = 0
    """Iterations that ``last.pt`` holds (0: none saved)."""
    events: TensorBoardLog | None = None
    """The TensorBoard copy of ``metrics.csv`` (``--logger tensorboard``)."""
    code: dict = dataclasses.field(default_factory=dict)
    """The code revision the run records in its files (:func:`~train.provenance.code_revision`)."""


def _setup(args: StageArgs, hold: Callable[[], None]) -> _StageRun:
    """Check the run dir, start the workers from scratch, a warm start or ``last.pt`` (options checked).

    ``hold()`` takes the stage's lock (:func:`train.run_lock.hold_stage`): before its files are read
    when the stage directory exists, else before it is created, so that nothing of a refused run
    is left behind.
    """
    if args.ray_address is not None:
        check_ray_address(args.ray_address)  # before any file is read or written
    out = args.stage_dir
    held = out.is_dir()
    if held:
        hold()
    task = stage_task(args)
    previous = _previous_result(args)
    start = previous
    if args.init_from is not None and not args.resume:  # a resumed run starts from last.pt
        start = _warm_start(args.init_from, args)
    last_path = out / "last.pt"
    resumed = None
    if args.resume:
        if not last_path.is_file():
            raise checkpoint.CheckpointError(f"--resume: no checkpoint at {last_path}")
        resumed = checkpoint.load(last_path)
        check_same_run(_saved_args(resumed, out), args, where=last_path)
        if resumed.get("iteration", 0) > args.iterations:
            raise checkpoint.CheckpointError(
                f"--iterations {args.iterations} is below the {resumed['iteration']} done in {out}"
            )
        _check_finite(resumed.get("trainer"), last_path)
    elif last_path.exists() or (out / "best.pt").exists():
        raise OptionError(f"{out} already holds a stage result; pass --resume or choose another --run-dir")
    if not held:
        hold()
    checkpoint.check_writable(out, what="run directory")  # before any world is built
    checkpoint.remove_temporaries(out)  # left by a save that was killed

    code = code_revision()
    mentors = resumed["mentors"] if resumed is not None else _initial_mentors(args, previous)
    spec = WorkerSpec(
        algo=args.algo,
        config=args.trainer_config,
        task=task,
        sim=args.sim,
        pmtg=args.pmtg,
        device=args.device,
        seed=args.seed,
        envs_per_member=args.num_envs // args.population,
        eval_envs_per_member=args.eval_envs_per_member,
        first_member=0,
        member_count=args.population,
    )
    group = WorkerGroup(
        spec,
        population=args.population,
        mentors=mentors,
        worker_count=args.workers,
        ray_address=args.ray_address,
    )
    run = _StageRun(out=out, group=group, task=task, start_iteration=0, env_steps=0, code=code)
    try:
        if resumed is not None:
            try:
                group.load_state_dict(resumed["trainer"])
            except (KeyError, RuntimeError, ValueError, IndexError) as exc:
                raise checkpoint.CheckpointError(
                    f"{last_path} does not match these options (population, network sizes, algorithm): {exc}"
                ) from exc
            run.start_iteration, run.env_steps = resumed["iteration"], resumed["env_steps"]
            run.saved_iteration = run.start_iteration
            run.search_returns = [np.asarray(r) for r in resumed.get("search_returns", [])]
            run.search_cleared = [np.asarray(r) for r in resumed.get("search_cleared", [])]
            if "gap_levels" in resumed:  # files of older versions start every env at level 0
                try:
                    group.call_per_member("set_gap_levels", resumed["gap_levels"])
                except ValueError as exc:
                    raise checkpoint.CheckpointError(f"{last_path}: {exc}") from None
        elif start is not None:
            group.call("load_member_state_dict", _with_own_noise(start, args).policy)
        _truncate_log(out / "metrics.csv", run.start_iteration, METRIC_FIELDS)
        _truncate_log(out / "pbt.csv", run.start_iteration)
        out.mkdir(parents=True, exist_ok=True)
        checkpoint.save_json(
            {
                "stage": args.stage,
                "args": dataclasses.asdict(args),
                "task": dataclasses.asdict(task),
                CODE_KEY: run.code,
            },
            out / "config.json",
        )
        group.call("start", args.seed + run.start_iteration)
        if args.logger == "tensorboard":
            run.events = TensorBoardLog(out / EVENT_DIR, first_iteration=run.start_iteration)
    except BaseException:
        group.close()
        raise
    return run


def _evaluate(group: WorkerGroup) -> dict[str, np.ndarray]:
    results = group.call("evaluate")
    keys = ("return_mean", "success_rate", "cleared_gap_rate")
    return {key: group.per_member(results, key) for key in keys}


def _diagnostics(group: WorkerGroup, results: list[dict]) -> dict[str, np.ndarray]:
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


def _search_step(
    args: StageArgs, run: _StageRun, iteration: int, train_return: np.ndarray, cleared: np.ndarray
) -> None:
    """Record the iteration's figures for population-based training (PBT), and exploit when due.

    Every ``search.interval`` iterations the worst members take the policy and a perturbed mentor of
    the best (ranked by ``search.ranking``); each exploit is a row of ``pbt.csv``.
    """
    run.search_returns.append(train_return)
    run.search_cleared.append(cleared)
    if (iteration + 1) % args.search.interval or iteration + 1 >= args.iterations:
        return
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a member that finished no episode: NaN
        returns = np.nanmean(np.stack(run.search_returns), axis=0)
        cleared_rate = np.nanmean(np.stack(run.search_cleared), axis=0) if run.search_cleared else None
    run.search_returns, run.search_cleared = [], []
    group = run.group
    mentors = np.concatenate(group.call("mentors"))
    exploits = plan_exploits(
        returns,
        mentors,
        cleared=cleared_rate,
        config=args.search,
        ranges=args.mentor_ranges,
        seed=args.seed,
        iteration=iteration,
    )
    states = {e.source: group.call_member(e.source, "member_state_dict") for e in exploits}
    for e in exploits:
        group.call_member(e.target, "copy_member", states[e.source], e.mentor)
    path = run.out / "pbt.csv"
    new = not path.exists()
    with checkpoint.writing(path), path.open("a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(
                [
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
                ]
            )
        for e in exploits:
            writer.writerow(
                [iteration, e.target, e.source, returns[e.target], returns[e.source], *e.mentor.tolist()]
            )


def _train(args: StageArgs, run: _StageRun) -> None:
    """The training loop: one iteration of every member, its metrics and ``last.pt`` after each."""
    group = run.group
    bar = tqdm(
        range(run.start_iteration, args.iterations),
        initial=run.start_iteration,
        total=args.iterations,
        desc=f"stage {args.stage}",
        unit="it",
        file=sys.stderr,
        dynamic_ncols=True,
    )
    for iteration in bar:
        t0 = time.perf_counter()
        results = group.call(
            "train_iteration", progress=iteration / args.iterations, seed=args.seed + iteration
        )
        _stop_if_nonfinite(group, iteration, run.out)
        iteration_steps = int(sum(int(r["env_steps"]) for r in results))
        run.env_steps += iteration_steps
        iteration_s = time.perf_counter() - t0
        train_return = group.per_member(results, "train_return")
        diagnostics = _diagnostics(group, results)
        learning = {key: group.per_member(results, key) for key in LEARNING_METRICS}
        train_success = group.per_member(results, "train_success")
        update_s = np.concatenate(
            [
                np.full(len(members), float(r["update_s"]))
                for r, members in zip(results, group.ranges, strict=True)
            ]
        )
        evaluation = None
        if args.eval_every and (iteration + 1) % args.eval_every == 0 and iteration + 1 < args.iterations:
            evaluation = _evaluate(group)
        rows = [
            {
                "iteration": iteration,
                "env_steps": run.env_steps,
                "member": p,
                "train_return": _float(train_return[p]),
                "train_success": _float(train_success[p]),
                "eval_return": _float(evaluation["return_mean"][p]) if evaluation else float("nan"),
                "eval_success": _float(evaluation["success_rate"][p]) if evaluation else float("nan"),
                "progress": iteration / args.iterations,
                "iteration_s": iteration_s,
                "update_s": _float(update_s[p]),
                **{key: _float(values[p]) for key, values in diagnostics.items()},
                **{key: _float(values[p]) for key, values in learning.items()},
            }
            for p in range(args.population)
        ]
        _log_metrics(run, rows)
        if args.search.kind == "pbt":
            _search_step(args, run, iteration, train_return, diagnostics["cleared_gap"])
        checkpoint.save(
            {
                "trainer": group.state_dict(),
                "iteration": iteration + 1,
                "env_steps": run.env_steps,
                "mentors": np.concatenate(group.call("mentors")),
                "gap_levels": np.concatenate(group.call("gap_levels")),
                "search_returns": [r.tolist() for r in run.search_returns],
                "search_cleared": [r.tolist() for r in run.search_cleared],
                "args": _plain_args(args),
                CODE_KEY: run.code,
            },
            run.out / "last.pt",
            per_member="trainer",
            population=args.population,
        )
        run.saved_iteration = iteration + 1
        finite = train_return[np.isfinite(train_return)]
        bar.set_postfix(
            best=f"{finite.max():.2f}" if finite.size else "-",
            mean=f"{finite.mean():.2f}" if finite.size else "-",
            sps=f"{iteration_steps / iteration_s:.0f}",
        )
    bar.close()


def _stop_if_nonfinite(group: WorkerGroup, iteration: int, out: Path) -> None:
    """Raise :class:`~train.errors.TrainingError` if a member's loss or state became non-finite.

    It is called before the iteration's metrics and ``last.pt`` are written.
    """
    flags = group.call("nonfinite")
    loss, state = group.per_member(flags, "loss"), group.per_member(flags, "state")
    if loss.any() or state.any():
        what = {(True, False): "loss", (False, True): "parameters"}.get(
            (bool(loss.any()), bool(state.any())), "loss and parameters"
        )
        members = [int(p) for p in np.flatnonzero(loss | state)]
        kept = f"{out / 'last.pt'} keeps the {iteration} before it" if iteration else "nothing was saved"
        raise TrainingError(
            f"training stopped: non-finite {what} of member(s) {members} in iteration {iteration + 1}; {kept}"
        )


def _finish(args: StageArgs, run: _StageRun) -> dict:
    """Evaluate every member, keep the best one's policy in ``best.pt``, write the summary."""
    group = run.group
    mentors = np.concatenate(group.call("mentors"))
    evaluation = _evaluate(group)
    eval_return = evaluation["return_mean"]
    best = int(rank_members(eval_return, evaluation["cleared_gap_rate"], ranking=args.search.ranking)[-1])
    _log_metrics(
        run,
        [
            {
                "iteration": args.iterations,
                "env_steps": run.env_steps,
                "member": p,
                "train_return": float("nan"),
                "train_success": float("nan"),
                "eval_return": _float(eval_return[p]),
                "eval_success": _float(evaluation["success_rate"][p]),
                "progress": 1.0,
                "iteration_s": float("nan"),
                "update_s": float("nan"),
            }
            for p in range(args.population)
        ],
    )
    result = stage_result(
        algo=args.algo,
        stage=args.stage,
        course=args.course,
        member=best,
        policy=group.call_member(best, "member_state_dict"),
        mentor=mentors[best],
        config=args.trainer_config,
        sim=args.sim,
        pmtg=args.pmtg,
        eval_return=eval_return[best],
        code=run.code,
    )
    checkpoint.save(result, run.out / "best.pt")
    summary = {
        "stage": args.stage,
        "course": args.course,
        "algo": args.algo,
        "population": args.population,
        "num_envs": args.num_envs,
        "workers": args.workers,
        "iterations": args.iterations,
        "env_steps": run.env_steps,
        "gap_size": final_gap_size(run.task),
        "best_member": best,
        "best_mentor": [float(v) for v in mentors[best]],
        "eval_return": [_float(v) for v in eval_return],
        "eval_success_rate": [_float(v) for v in evaluation["success_rate"]],
        "best_eval_return": _float(eval_return[best]),
        "eval_cleared_gap_rate": [_float(v) for v in evaluation["cleared_gap_rate"]],
        "ranking": args.search.ranking,
    }
    checkpoint.save_json(summary, run.out / "summary.json")
    return summary


def run_stage(args: StageArgs) -> dict:
    """Train one stage and return its summary (also written to ``summary.json``).

    The stage's directory is held exclusively while it trains (:func:`train.run_lock.hold_stage`).

    Raises:
        RunLockedError: Another process trains this stage or runs a pipeline in ``run_dir``.
        RunStopped: A save failed (a full disk, ...) or a worker was lost; the message says what
            the stage's files keep.
    """
    validate(args)
    with contextlib.ExitStack() as locks:
        run = _setup(args, lambda: locks.enter_context(run_lock.hold_stage(args.run_dir, args.stage)))
        try:
            _train(args, run)
            return _finish(args, run)
        except (OutputError, WorkerLostError) as exc:
            raise _stopped(exc, run) from None
        finally:
            run.group.close()
            if run.events is not None:
                run.events.close()


def _stopped(exc: Exception, run: _StageRun) -> RunStopped:
    """The error of a run stopped by ``exc``, naming what its files keep to resume from."""
    last = run.out / "last.pt"
    if run.saved_iteration:
        return RunStopped(f"{exc}; {last} keeps iteration {run.saved_iteration}", resumable=True)
    return RunStopped(f"{exc}; nothing was saved: start the stage again", resumable=False)


def main(argv: list[str] | None = None) -> None:
    """Command line: train one stage for the whole population and print its summary."""
    args = tyro.cli(StageArgs, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    with exit_on_error(resume="train.stage", argv=argv):
        summary = run_stage(args)
    print(
        f"stage {summary['stage']}: best member {summary['best_member']} "
        f"eval return {summary['best_eval_return']:.3f}, {summary['env_steps']} env steps, "
        f"results in {args.stage_dir}"
    )


if __name__ == "__main__":
    main()
