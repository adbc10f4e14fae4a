"""Trained policies from stage results, the evaluation tasks, and recorded first episodes.

Shared by the evaluation, analysis and export tools:

* :func:`load_checkpoint` reads a stage result (``RUN_DIR/stage_<s>/best.pt``, written by
  ``python -m train.stage``) and :meth:`PolicyCheckpoint.trainer` rebuilds its policy as a
  one-member trainer on a device;
* :func:`evaluation_task` is the paper's per-stage evaluation task, optionally with the gap
  fixed at one start and size;
* :func:`run_episodes` runs the deterministic policy for the first episode of every env and
  classifies how each ended; with an :class:`EpisodeRecorder` it also keeps the body poses,
  motor records and mentor-target state of every policy step (:class:`EpisodeRecord`).

Time base of a record: policy step ``k`` (``k = 1 .. L`` for an episode of ``L`` steps) ends at
``t = k dt``, ``dt`` = 10 ms. Body poses are sampled at the start of every step, ``t = (k - 1) dt``
(the pose after the last step is lost to the env's automatic reset); motor records and forward
velocity are those of the step's last physics step, at ``t = k dt``.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import typing
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import warp as wp
from tqdm import tqdm

from agile_newton.learn import (
    ALGORITHMS,
    Algorithm,
    EnvSpec,
    Trainer,
    TrainerConfig,
    make_trainer,
    run_first_episodes,
    slice_member_state,
)
from agile_newton.pmtg import PMTGConfig
from agile_newton.sim import SimConfig
from agile_newton.task import CourseName, Stage, TaskConfig, UniformCurriculum, final_task, fixed, make_task
from train import checkpoint as ckpt

if TYPE_CHECKING:
    from agile_newton.env import MentorEnv

STAGES: tuple[Stage, ...] = ("1", "2", "3", "baseline")
"""Stages a stage result can come from."""
RUN_DIR_PREFERENCE: tuple[Stage, ...] = ("3", "2", "1", "baseline")
"""Stage results a run directory is searched for, in this order, when no stage is named."""
OUTCOMES: tuple[str, ...] = ("success", "fell_into_gap", "fell_over", "nonfinite", "timeout")
"""How a first episode can end; :attr:`EpisodeResults.outcome` indexes this tuple."""
_REQUIRED_KEYS = ("algo", "stage", "course", "policy", "mentor", "config")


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


@dataclasses.dataclass(frozen=True, kw_only=True)
class PolicyCheckpoint:
    """A stage result: the best member's policy with its mentor and hyperparameters.

    Attributes:
        path: The ``best.pt`` file.
        algo: ``"ppo"`` or ``"ars"``.
        stage: Stage that produced it.
        course: Course it was trained on (``"gap"`` or ``"hurdle"``).
        member: Index of the member in its stage population.
        mentor: Mentor parameters ``M1..M5``, shape ``(5,)``.
        config: Hyperparameters of the trainer.
        policy: The member's state (:meth:`~agile_newton.learn.Trainer.member_state_dict`).
        eval_return: Mean evaluation return the stage measured.
        sim: Simulation settings it was trained with; its envs are built with them.
        pmtg: Trajectory-generator ranges (the action map) it was trained with.
        note: What the checkpoint records about how faithfully these settings replay it, if anything.
    """

    path: Path
    algo: Algorithm
    stage: Stage
    course: CourseName
    member: int
    mentor: np.ndarray
    config: TrainerConfig
    policy: dict
    eval_return: float
    sim: SimConfig
    pmtg: PMTGConfig
    note: str | None = None

    def env(self, num_envs: int, *, task: TaskConfig, device: str = "cpu", seed: int = 0) -> MentorEnv:
        """A :class:`~agile_newton.env.MentorEnv` of ``num_envs`` envs for this checkpoint.

        The env has the checkpoint's mentor, simulation settings and action map.
        """
        from agile_newton.env import MentorEnv

        return MentorEnv(
            num_envs,
            task=task,
            device=device,
            seed=seed,
            mentors=self.mentor,
            sim_config=self.sim,
            pmtg_config=self.pmtg,
        )

    def trainer(self, device: torch.device | str, *, config: TrainerConfig | None = None) -> Trainer:
        """The policy as a one-member trainer on ``device``; act with ``act_deterministic``.

        Args:
            device: Device of the trainer.
            config: Hyperparameters (network sizes) of the trainer to load the policy into;
                ``None`` takes the checkpoint's own.

        Raises:
            CheckpointError: The stored policy does not fit the network that config describes.
        """
        from agile_newton.env import MentorEnv

        spec = EnvSpec(
            obs_layout=MentorEnv.obs_layout,
            obs_dim=MentorEnv.obs_dim,
            action_dim=MentorEnv.action_dim,
            population=1,
            num_envs=1,
            device=torch.device(device),
        )
        trainer = make_trainer(self.algo, spec, config=self.config if config is None else config, seed=0)
        try:
            trainer.load_member_state_dict(self.policy)
        except (KeyError, RuntimeError) as exc:
            network = "its config" if config is None else "the network of these options"
            raise ckpt.CheckpointError(f"{self.path}: policy does not match {network} ({exc})") from exc
        return trainer


def stage_result(
    *,
    algo: Algorithm,
    stage: Stage,
    course: CourseName,
    member: int,
    policy: dict,
    mentor: np.ndarray | None,
    config: TrainerConfig,
    sim: SimConfig,
    pmtg: PMTGConfig,
    eval_return: float,
    code: dict,
) -> dict:
    """A stage result (the content of a ``best.pt``), which :func:`load_checkpoint` reads.

    Args:
        algo: The learner.
        stage: Stage it is the result of.
        course: Course it was trained on.
        member: Index of the member in its population.
        policy: The member's state (:meth:`~agile_newton.learn.Trainer.member_state_dict`).
        mentor: Its mentor ``M1..M5``; ``None`` for a task without one (the default mentor is kept).
        config: Hyperparameters of its trainer.
        sim: Simulation settings it was trained with.
        pmtg: Trajectory-generator settings it was trained with.
        eval_return: Its mean evaluation return (NaN if none was measured).
        code: The code revision that trained it (:func:`train.provenance.code_revision`).
    """
    from agile_newton.env import MentorEnv
    from agile_newton.task import DEFAULT_MENTOR
    from train.provenance import CODE_KEY

    return {
        "algo": algo,
        "stage": stage,
        "course": course,
        "member": int(member),
        "policy": policy,
        "mentor": [float(v) for v in (DEFAULT_MENTOR if mentor is None else mentor)],
        "config": dataclasses.asdict(config),
        "sim": dataclasses.asdict(sim),
        "pmtg": dataclasses.asdict(pmtg),
        "obs_layout": {name: list(span) for name, span in MentorEnv.obs_layout.items()},
        "action_dim": MentorEnv.action_dim,
        "eval_return": float(eval_return),
        CODE_KEY: code,
    }


def resolve_checkpoint(source: Path, *, stage: Stage | None = None, name: str = "best.pt") -> Path:
    """The checkpoint file a path names: the file itself, or a run directory's ``stage_<s>/<name>``.

    Args:
        source: A checkpoint file or a run directory holding ``stage_<s>/<name>``.
        stage: Stage whose file to take from a run directory; ``None`` takes the first of
            :data:`RUN_DIR_PREFERENCE` present. Ignored for a file.
        name: The file to look for in a run directory: ``best.pt`` (a stage result) or
            ``last.pt`` (a training state).

    Raises:
        CheckpointError: Nothing suitable exists at ``source``.
    """
    source = Path(source)
    if not source.is_dir():
        if not source.is_file():
            raise ckpt.CheckpointError(f"checkpoint not found: {source}")
        return source
    candidates = [stage] if stage is not None else list(RUN_DIR_PREFERENCE)
    for s in candidates:
        path = source / f"stage_{s}" / name
        if path.is_file():
            return path
    looked = ", ".join(f"stage_{s}/{name}" for s in candidates)
    raise ckpt.CheckpointError(f"no stage result in {source} (looked for {looked})")


def _config(algo: str, values: dict, path: Path) -> TrainerConfig:
    cls, _ = ALGORITHMS[algo]
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ckpt.CheckpointError(f"{path}: unknown {algo} config fields {unknown}")
    # dataclasses.asdict keeps tuples, but a round trip through JSON-like storage may give lists
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def config_from_dict(cls, values: Any, *, where: str) -> Any:
    """Rebuild the (nested) dataclass ``cls`` from its :func:`dataclasses.asdict` form.

    Every field must be present and no other: a saved config that lacks a field was written by
    code that did not have the option, so what it did instead is not known. The exception is a
    field marked ``metadata={"added": True}``: one whose default is what the code before it did,
    so a saved config without it takes the default.

    Args:
        cls: The dataclass.
        values: Its saved fields (lists stand for tuples).
        where: Where the values come from, for the error message (e.g. ``"best.pt: sim"``).

    Raises:
        CheckpointError: Unknown or missing fields, a value outside a field's choices, or values
            the dataclass rejects.
    """
    if not isinstance(values, dict):
        raise ckpt.CheckpointError(
            f"{where} must be a dict of {cls.__name__} fields, got {type(values).__name__}"
        )
    types = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(names))
    added = {f.name for f in dataclasses.fields(cls) if f.metadata.get("added")}
    missing = [n for n in names if n not in values and n not in added]
    if unknown or missing:
        detail = "; ".join(
            [f"unknown fields {unknown}"] * bool(unknown) + [f"missing fields {missing}"] * bool(missing)
        )
        raise ckpt.CheckpointError(f"{where}: this code cannot honour the saved {cls.__name__} ({detail})")
    kwargs = {}
    for name in names:
        if name not in values:
            continue  # an added field, at its default
        value, kind = values[name], types[name]
        if dataclasses.is_dataclass(kind):
            value = config_from_dict(kind, value, where=f"{where}.{name}")
        elif isinstance(value, list):
            value = tuple(value)
        if typing.get_origin(kind) is typing.Literal and value not in typing.get_args(kind):
            raise ckpt.CheckpointError(
                f"{where}.{name}: this code cannot honour {value!r} (one of {list(typing.get_args(kind))})"
            )
        kwargs[name] = value
    try:
        config = cls(**kwargs)
        if callable(getattr(config, "validate", None)):
            config.validate()
        return config
    except (TypeError, ValueError) as exc:
        raise ckpt.CheckpointError(
            f"{where}: this code cannot honour the saved {cls.__name__} ({exc})"
        ) from None


def load_checkpoint(
    source: str | Path, *, stage: Stage | None = None, member: int | None = None
) -> PolicyCheckpoint:
    """Read a stage result, or one member of a training state.

    Args:
        source: A ``best.pt`` file or a run directory (see :func:`resolve_checkpoint`); with
            ``member``, a ``last.pt`` file or a run directory holding one.
        stage: Stage to take from a run directory.
        member: Take this member's current policy from a training state (``last.pt``) instead;
            its evaluation return is NaN (a training state records none).

    Raises:
        CheckpointError: The file is missing, unreadable, unsafe or not a stage result (or, with
            ``member``, not a training state, or one without that member); its policy holds
            non-finite values; or it lacks the simulation and PMTG settings it was trained with
            (``"sim"``, ``"pmtg"``), or holds ones this code cannot honour; or it records an
            observation layout or action width other than this env's (:func:`check_env_layout`).
    """
    path = resolve_checkpoint(Path(source), stage=stage, name="best.pt" if member is None else "last.pt")
    data = ckpt.load(path)
    if not isinstance(data, dict):
        raise ckpt.CheckpointError(f"{path} is not a stage result (holds a {type(data).__name__})")
    if "trainer" in data and "policy" not in data:
        if member is None:
            raise ckpt.CheckpointError(
                f"{path} is a training state (last.pt); pass the stage result best.pt, or pick a "
                "member of the training state with --member"
            )
        data = _member_result(path, data, member)
    elif member is not None:
        raise ckpt.CheckpointError(f"--member picks a member of a training state (last.pt), not of {path}")
    missing = [k for k in _REQUIRED_KEYS if k not in data]
    if missing:
        raise ckpt.CheckpointError(f"{path} is not a stage result (missing {missing})")
    if data["algo"] not in ALGORITHMS:
        raise ckpt.CheckpointError(f"{path}: unknown algo {data['algo']!r}")
    if str(data["stage"]) not in STAGES or data["course"] not in typing.get_args(CourseName):
        raise ckpt.CheckpointError(f"{path}: unknown stage {data['stage']!r} or course {data['course']!r}")
    mentor = np.asarray(data["mentor"], dtype=np.float32)
    if mentor.shape != (5,):
        raise ckpt.CheckpointError(f"{path}: mentor must have 5 values, got shape {mentor.shape}")
    nonfinite = ckpt.nonfinite_entries(data["policy"])
    if nonfinite or not np.isfinite(mentor).all():
        names = ", ".join(nonfinite[:3]) + (" ..." if len(nonfinite) > 3 else "") if nonfinite else "mentor"
        raise ckpt.CheckpointError(f"{path}: non-finite parameters ({names}); refusing to use it")
    absent = [k for k in ("sim", "pmtg") if k not in data]
    if absent:
        raise ckpt.CheckpointError(
            f"{path} does not record the simulation and PMTG settings it was trained with "
            f"(no {' or '.join(repr(k) for k in absent)}); it cannot be replayed faithfully"
        )
    check_env_layout(data, path)
    return PolicyCheckpoint(
        path=path,
        algo=data["algo"],
        stage=str(data["stage"]),
        course=data["course"],
        member=int(data.get("member", 0)),
        mentor=mentor,
        config=_config(data["algo"], dict(data["config"]), path),
        policy=data["policy"],
        eval_return=float(data.get("eval_return", float("nan"))),
        sim=config_from_dict(SimConfig, data["sim"], where=f"{path}: sim"),
        pmtg=config_from_dict(PMTGConfig, data["pmtg"], where=f"{path}: pmtg"),
        note=data.get("note"),
    )


def check_env_layout(result: dict, path: Path) -> None:
    """Refuse a stage result whose recorded observation layout or action width is not this env's.

    Every stage result written since they are recorded holds ``"obs_layout"`` (name to
    ``[start, stop]``) and ``"action_dim"`` (:func:`stage_result`); those of older versions hold
    neither and pass.

    Args:
        result: The content of a ``best.pt``.
        path: Its file, for the message.

    Raises:
        CheckpointError: A recorded layout or width differs from
            :attr:`~agile_newton.env.MentorEnv.obs_layout` or ``action_dim``, or is unreadable.
    """
    from agile_newton.env import MentorEnv

    now = {name: list(span) for name, span in MentorEnv.obs_layout.items()}
    try:
        saved = {str(k): [int(v) for v in span] for k, span in dict(result.get("obs_layout", now)).items()}
        action_dim = int(result.get("action_dim", MentorEnv.action_dim))
    except (TypeError, ValueError):
        raise ckpt.CheckpointError(f"{path}: unreadable obs_layout or action_dim") from None
    if saved != now:
        differ = ", ".join(sorted(k for k in saved.keys() | now.keys() if saved.get(k) != now.get(k)))
        raise ckpt.CheckpointError(
            f"{path} was trained on another observation layout than this env's (differing in {differ}); "
            "its policy cannot read these observations"
        )
    if action_dim != MentorEnv.action_dim:
        raise ckpt.CheckpointError(
            f"{path} was trained for {action_dim} actions; this env takes {MentorEnv.action_dim}"
        )


def _member_result(path: Path, state: dict, member: int) -> dict:
    """One member of a training state (``last.pt``) in the form of a stage result (``best.pt``)."""
    args = state.get("args")
    keys = ("algo", "stage", "course", "population", "num_envs", "sim", "pmtg")
    if not isinstance(args, dict) or any(k not in args for k in keys) or args["algo"] not in ALGORITHMS:
        raise ckpt.CheckpointError(f"{path}: a training state without the options of its run")
    population = int(args["population"])
    if not 0 <= member < population:
        raise ckpt.CheckpointError(f"--member {member}: {path} holds members 0 to {population - 1}")
    from agile_newton.env import MentorEnv

    algo = args["algo"]
    config = _config(algo, dict(args[algo]), path)
    spec = EnvSpec(
        obs_layout=MentorEnv.obs_layout,
        obs_dim=MentorEnv.obs_dim,
        action_dim=MentorEnv.action_dim,
        population=1,
        num_envs=int(args["num_envs"]) // population,
        device=torch.device("cpu"),
    )
    trainer = make_trainer(algo, spec, config=config, seed=0)  # the one member only
    try:
        trainer.load_state_dict(slice_member_state(state["trainer"], range(member, member + 1)))
    except (KeyError, RuntimeError, TypeError, ValueError, IndexError) as exc:
        raise ckpt.CheckpointError(f"{path}: training state does not match its options ({exc})") from exc
    return {
        "algo": algo,
        "stage": args["stage"],
        "course": args["course"],
        "member": member,
        "policy": trainer.member_state_dict(0),
        "mentor": np.asarray(state["mentors"][member], dtype=np.float32),
        "config": args[algo],
        "sim": args["sim"],
        "pmtg": args["pmtg"],
    }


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
    """
    task = final_task(make_task(stage, course))
    if gap_start is not None:
        task = dataclasses.replace(task, gap_start=UniformCurriculum(low=gap_start, high=fixed(gap_start)))
    if gap_size is not None:
        task = dataclasses.replace(task, gap_size=UniformCurriculum(low=gap_size, high=fixed(gap_size)))
    if episode_seconds is not None:
        if not episode_seconds > 0.0:
            raise ValueError(f"episode_seconds must be positive, got {episode_seconds}")
        task = dataclasses.replace(task, episode_seconds=float(episode_seconds))
    return task


@dataclasses.dataclass(frozen=True)
class EpisodeResults:
    """First-episode results of every env, NumPy arrays of shape ``(E,)``.

    Attributes:
        outcome: Index into :data:`OUTCOMES`.
        episode_return: Undiscounted return.
        length: Policy steps.
        mean_forward_speed: Mean trunk velocity along the course over the episode [m/s].
        max_x: Farthest trunk position along the course in the episode [m].
        gap_start: Gap start of the episode [m].
        gap_size: Gap size of the episode [m].
        nonfinite_actions: Policy steps whose action held a NaN or an infinity.
    """

    outcome: np.ndarray
    episode_return: np.ndarray
    length: np.ndarray
    mean_forward_speed: np.ndarray
    max_x: np.ndarray
    gap_start: np.ndarray
    gap_size: np.ndarray
    nonfinite_actions: np.ndarray

    @staticmethod
    def concatenate(parts: list[EpisodeResults]) -> EpisodeResults:
        """Join the results of several batches."""
        return EpisodeResults(
            *(np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(EpisodeResults))
        )

    def take(self, count: int) -> EpisodeResults:
        """The first ``count`` episodes."""
        return EpisodeResults(*(getattr(self, f.name)[:count] for f in dataclasses.fields(EpisodeResults)))


@dataclasses.dataclass(frozen=True)
class EpisodeRecord:
    """One recorded first episode of ``L`` policy steps (time base in the module docstring).

    Attributes:
        dt: Policy step [s].
        course: ``"gap"`` or ``"hurdle"``.
        gap_start: Gap start [m].
        gap_size: Gap size [m].
        hurdle_height: Hurdle height [m], 0 without a hurdle.
        use_mentor: Whether the episode had a mentor target to reach.
        mentor_target: Mentor target position [m], shape ``(3,)``.
        outcome: One of :data:`OUTCOMES`.
        episode_return: Undiscounted return.
        body_q: Body poses (position, quaternion xyzw) at the start of each step, ``(L, B, 7)``.
        collected: Whether the mentor target was reached, at the same times, ``(L,)``.
        forward_velocity: Trunk velocity along x at the end of each step [m/s], ``(L,)``.
        motor_torque: Output torque per motor [N m], ``(L, 12)``.
        motor_speed: Joint speed per motor [rad/s], ``(L, 12)``.
        mechanical_power: Mechanical output power per motor [W], ``(L, 12)``.
        electrical_power: Electrical input power per motor [W], ``(L, 12)``.
    """

    dt: float
    course: str
    gap_start: float
    gap_size: float
    hurdle_height: float
    use_mentor: bool
    mentor_target: np.ndarray
    outcome: str
    episode_return: float
    body_q: np.ndarray
    collected: np.ndarray
    forward_velocity: np.ndarray
    motor_torque: np.ndarray
    motor_speed: np.ndarray
    mechanical_power: np.ndarray
    electrical_power: np.ndarray

    @property
    def length(self) -> int:
        """Policy steps ``L``."""
        return int(self.body_q.shape[0])

    @property
    def pose_time(self) -> np.ndarray:
        """Times of :attr:`body_q` and :attr:`collected`, ``k dt`` for ``k = 0 .. L-1`` [s]."""
        return np.arange(self.length) * self.dt

    @property
    def step_time(self) -> np.ndarray:
        """Times of the motor records and :attr:`forward_velocity`, ``k dt`` for ``k = 1 .. L`` [s]."""
        return (np.arange(self.length) + 1) * self.dt


class EpisodeRecorder:
    """Keeps the per-step state of every env of a :class:`~agile_newton.env.MentorEnv` run.

    Pass it to :func:`run_episodes`; afterwards :meth:`records` cuts each env's first episode.
    Everything stays on the env's device until :meth:`records`.
    """

    _MOTOR_FIELDS = (
        ("motor_torque", "torque"),
        ("motor_speed", "speed"),
        ("mechanical_power", "mechanical_power"),
        ("electrical_power", "electrical_power"),
    )

    def __init__(self):
        self._env = None
        self._frames: dict[str, list[torch.Tensor]] = {}

    def begin(self, env: MentorEnv) -> None:
        """Start recording after ``env.reset()``: the layout, mentor target and first poses."""
        self._env = env
        self._body_q = wp.to_torch(env.sim.body_q)
        self._motor = {name: wp.to_torch(getattr(env.sim.drive, attr)) for name, attr in self._MOTOR_FIELDS}
        self._layout = {
            "gap_start": wp.to_torch(env.course.gap_start).clone(),
            "gap_size": wp.to_torch(env.course.gap_size).clone(),
            "hurdle_height": wp.to_torch(env.course.hurdle_height).clone(),
            "mentor_target": env.mentor_target().clone(),
        }
        self._frames = {name: [] for name in ("body_q", "collected", "forward_velocity", *self._motor)}
        self._pose()

    def _pose(self) -> None:
        self._frames["body_q"].append(self._body_q.clone())
        self._frames["collected"].append(self._env.collected.clone())

    def step(self, info: dict[str, torch.Tensor]) -> None:
        """Record the step just taken (``info`` as :meth:`MentorEnv.step` returns it)."""
        self._frames["forward_velocity"].append(info["forward_velocity"].clone())
        for name, view in self._motor.items():
            self._frames[name].append(view.clone())
        self._pose()

    def records(self, results: EpisodeResults) -> list[EpisodeRecord]:
        """Each env's first episode, cut to its length."""
        env = self._env
        frames = {name: torch.stack(values).cpu().numpy() for name, values in self._frames.items()}
        # to the micrometre: float32 0.9 reads 0.9, not 0.8999999761581421
        layout = {
            name: np.round(value.cpu().numpy().astype(np.float64), 6) for name, value in self._layout.items()
        }
        out = []
        for i in range(env.num_envs):
            n = int(results.length[i])
            out.append(
                EpisodeRecord(
                    dt=env.dt,
                    course=env.task.course,
                    gap_start=float(layout["gap_start"][i]),
                    gap_size=float(layout["gap_size"][i]),
                    hurdle_height=float(layout["hurdle_height"][i]),
                    use_mentor=env.task.use_mentor,
                    mentor_target=layout["mentor_target"][i],
                    outcome=OUTCOMES[int(results.outcome[i])],
                    episode_return=float(results.episode_return[i]),
                    body_q=frames["body_q"][:n, i],
                    collected=frames["collected"][:n, i],
                    **{name: frames[name][:n, i] for name in ("forward_velocity", *self._motor)},
                )
            )
        return out


@torch.no_grad()
def run_episodes(
    env: MentorEnv,
    act: Callable[[torch.Tensor], torch.Tensor],
    *,
    seed: int,
    recorder: EpisodeRecorder | None = None,
    desc: str | None = None,
) -> EpisodeResults:
    """Reset ``env`` and run ``act`` until the first episode of every env has ended.

    Episodes end by the env's own rules (success, a fall, or the time limit), so the loop takes
    at most ``env.max_episode_steps`` steps. What an env does after its first episode is ignored.

    Args:
        env: A :class:`~agile_newton.env.MentorEnv`.
        act: Maps observations ``(E, obs_dim)`` to actions ``(E, action_dim)``.
        seed: Passed to ``env.reset`` (draws the course layouts).
        recorder: Records every step when given.
        desc: Label of a progress bar (stderr, in policy steps); ``None`` shows none.
    """
    e, dev = env.num_envs, env.device
    layout: dict[str, torch.Tensor] = {}
    outcome = torch.full((e,), OUTCOMES.index("timeout"), dtype=torch.long, device=dev)
    speed_sum = torch.zeros(e, device=dev)
    max_x = torch.full((e,), -math.inf, device=dev)
    nonfinite_actions = torch.zeros(e, dtype=torch.long, device=dev)
    bar = tqdm(
        total=env.max_episode_steps,
        desc=desc,
        unit="step",
        file=sys.stderr,
        leave=False,
        dynamic_ncols=True,
        disable=desc is None,
    )

    def after_reset() -> None:
        layout["gap_start"] = wp.to_torch(env.course.gap_start).clone()
        layout["gap_size"] = wp.to_torch(env.course.gap_size).clone()
        if recorder is not None:
            recorder.begin(env)

    def after_step(info: dict[str, torch.Tensor], alive: torch.Tensor, done: torch.Tensor) -> None:
        if recorder is not None:
            recorder.step(info)
        speed_sum.add_(torch.where(alive, info["forward_velocity"], 0.0))
        torch.maximum(max_x, torch.where(alive, info["trunk_x"], -math.inf), out=max_x)
        nonfinite_actions.add_(alive & info["nonfinite_action"])
        ended = alive & done
        for name in OUTCOMES[:-1]:  # a timeout is the default
            outcome.masked_fill_(ended & info[name], OUTCOMES.index(name))
        bar.update()

    first = run_first_episodes(
        env, act, horizon=env.max_episode_steps, seed=seed, after_reset=after_reset, after_step=after_step
    )
    bar.close()
    return EpisodeResults(
        outcome=outcome.cpu().numpy(),
        episode_return=first.returns.cpu().numpy(),
        length=first.lengths.cpu().numpy(),
        mean_forward_speed=(speed_sum / first.lengths.clamp(min=1)).cpu().numpy(),
        max_x=max_x.cpu().numpy(),
        gap_start=layout["gap_start"].cpu().numpy(),
        gap_size=layout["gap_size"].cpu().numpy(),
        nonfinite_actions=nonfinite_actions.cpu().numpy(),
    )


def record_episode(
    policy: PolicyCheckpoint, task: TaskConfig, *, device: str = "cpu", seed: int = 0, desc: str | None = None
) -> tuple[EpisodeRecord, MentorEnv]:
    """Run and record one first episode of ``policy`` on ``task`` in a one-env world.

    Args:
        policy: The stage result to run (its mentor places the target).
        task: The episode's task (e.g. from :func:`evaluation_task` with a fixed gap).
        device: Warp device name.
        seed: Seed of the env.
        desc: Progress-bar label; ``None`` shows none.

    Returns:
        ``(record, env)``: the :class:`EpisodeRecord` and the env (its ``sim.model`` describes
        the bodies and shapes the poses refer to).
    """
    env = policy.env(1, task=task, device=device, seed=seed)
    trainer = policy.trainer(env.device)
    recorder = EpisodeRecorder()
    results = run_episodes(env, trainer.act_deterministic, seed=seed, recorder=recorder, desc=desc)
    return recorder.records(results)[0], env
