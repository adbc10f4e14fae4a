"""Stage results as policies: the ``best.pt`` a stage writes, read back and rebuilt as a trainer.

:func:`stage_result` is the content of a stage result (``RUN_DIR/stage_<s>/best.pt``, written by
``python -m train.stage``); :func:`load_checkpoint` reads one (or one member of a training state,
``last.pt``) after checking it, and :meth:`PolicyCheckpoint.trainer` rebuilds its policy as a
one-member trainer on a device. Shared by the stages and the evaluation, analysis and export tools.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from agile_newton.learn import (
    ALGORITHMS,
    Algorithm,
    EnvSpec,
    Trainer,
    TrainerConfig,
    make_trainer,
    slice_member_state,
)
from agile_newton.pmtg import PMTGConfig
from agile_newton.sim import SimConfig
from agile_newton.task import CourseName, Stage, TaskConfig
from train import checkpoint as ckpt

if TYPE_CHECKING:
    from agile_newton.env import MentorEnv

STAGES: tuple[Stage, ...] = ("1", "2", "3", "baseline")
"""Stages a stage result can come from."""
RUN_DIR_PREFERENCE: tuple[Stage, ...] = ("3", "2", "1", "baseline")
"""Stage results a run directory is searched for, in this order, when no stage is named."""
_REQUIRED_KEYS = ("algo", "stage", "course", "policy", "mentor", "config")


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
    or moves the robot as it did (``SimConfig``'s MuJoCo options), so a saved config without it
    takes the default.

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
