"""What a stage starts from, checked against its options: its own ``last.pt``, or another policy.

A resumed stage (``--resume``) continues from ``last.pt`` with the options it was started with:
:func:`check_same_run` refuses any other option that would change the results, naming it. A stage
that already finished is kept (:func:`finished_summary`). Stages 2 and 3 start from the previous
stage's result (:func:`previous_result`), stage 1 and the baseline may start from another stage
result (``--init-from``, :func:`warm_start`); either takes the stage's own exploration noise
(:func:`with_own_noise`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from agile_newton.errors import OptionError
from agile_newton.sim import EXECUTION_FIELDS
from agile_newton.task import TaskConfig, final_gap_size
from train import checkpoint
from train.stage_options import PREVIOUS_STAGE, StageArgs, plain_options, stage_task
from train.stage_result import PolicyCheckpoint, config_from_dict, load_checkpoint

RESUME_MAY_CHANGE = ("resume", "workers", "ray_address", "run_dir", "logger") + tuple(
    f"sim.{name}" for name in EXECUTION_FIELDS
)
"""Options a resumed run may give differently: they do not change its results (the settings of
:data:`agile_newton.sim.EXECUTION_FIELDS`: the graph, and the buffer capacities where nothing
overflows them; an episode that does ends as a physics fault)."""
SETTINGS_FILES = {"leap_program": "pmtg"}
"""Options that name a file of settings, and the option group they set. A run that does not record
the file (one started with those settings given as options) is checked on the settings alone."""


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
    accepted at its default, which is what every option added keeps: the behaviour from before;
    a settings file the run does not record, at any value (:data:`SETTINGS_FILES`).

    Args:
        saved: The options the run was started with.
        args: The options given now.
        where: The file ``saved`` comes from, for the message.
        extend: Allow a larger ``iterations`` (continuing a stage); otherwise it must be the same.

    Raises:
        CheckpointError: An option differs (the message names it), or ``iterations`` shrank.
    """
    old, new = _flatten(saved), _flatten(plain_options(args))
    defaults = _flatten(plain_options(type(args)()))
    for name in sorted(old.keys() | new.keys()):
        if name in RESUME_MAY_CHANGE or (name in SETTINGS_FILES and name not in old):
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


def recorded_options(config_path: Path) -> dict:
    """The options a stage's ``config.json`` records (its ``"args"``, older names translated).

    Raises:
        CheckpointError: The file is missing, unreadable or records no options.
    """
    try:
        return checkpoint.current_names(json.loads(config_path.read_text()))["args"]
    except (OSError, ValueError, KeyError, TypeError):
        raise checkpoint.CheckpointError(
            f"{config_path} records no readable options to check the new ones against"
        ) from None


def finished_summary(args: StageArgs) -> dict | None:
    """The summary of the stage ``args`` describe if it finished with these options, else ``None``.

    ``None`` also for a finished stage that ``--resume`` extends to more iterations.

    Raises:
        CheckpointError: It finished with other options (the message names one), or its
            ``summary.json`` or ``config.json`` is unreadable.
        OptionError: More iterations without ``--resume``.
    """
    path = args.stage_dir / "summary.json"
    if not path.is_file():
        return None
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise checkpoint.CheckpointError(f"stage summary {path} is unreadable ({exc})") from None
    config_path = args.stage_dir / "config.json"
    saved = recorded_options(config_path)
    done = saved.get("iterations")
    if isinstance(done, int) and args.iterations > done:
        if args.resume:
            return None
        raise OptionError(
            f"{args.stage_dir} holds a stage finished at {done} iterations; pass --resume to extend it "
            f"to {args.iterations}, or choose another --run-dir"
        )
    if isinstance(done, int) and args.iterations < done:
        raise checkpoint.CheckpointError(
            f"--iterations {args.iterations} is below the {done} of the stage finished in {args.stage_dir}; "
            "give its iterations or choose another --run-dir"
        )
    check_same_run(saved, args, where=config_path, extend=False)
    return summary


def resumed_state(args: StageArgs) -> dict | None:
    """The training state ``--resume`` continues from (``last.pt``, its options checked), else ``None``.

    Raises:
        CheckpointError: ``--resume`` without a ``last.pt``, or one unreadable, non-finite or of
            other options (:func:`check_same_run`), or with more iterations done than asked.
        OptionError: The stage directory holds a result and ``--resume`` is not given.
    """
    out = args.stage_dir
    last_path = out / "last.pt"
    if not args.resume:
        if any((out / name).exists() for name in ("best.pt", "summary.json")):
            raise OptionError(
                f"{out} already holds a stage result; pass --resume or choose another --run-dir"
            )
        if last_path.exists():
            raise OptionError(
                f"{out} holds an interrupted stage; pass --resume to continue it, or choose another --run-dir"
            )
        return None
    if not last_path.is_file():
        raise checkpoint.CheckpointError(f"--resume: no checkpoint at {last_path}")
    resumed = checkpoint.load(last_path)
    check_same_run(_saved_args(resumed, out), args, where=last_path)
    if resumed.get("iteration", 0) > args.iterations:
        raise checkpoint.CheckpointError(
            f"--iterations {args.iterations} is below the {resumed['iteration']} done in {out}"
        )
    _check_finite(resumed.get("trainer"), last_path)
    return resumed


def _saved_args(last: dict, out: Path) -> dict:
    """The options ``last.pt`` records, or those of ``config.json`` beside it (older files)."""
    if isinstance(last.get("args"), dict):
        return last["args"]
    try:
        return recorded_options(out / "config.json")
    except checkpoint.CheckpointError:
        raise checkpoint.CheckpointError(
            f"--resume: {out} records no readable options (config.json) to check the new ones against"
        ) from None


def _check_finite(state, path: Path) -> None:
    bad = checkpoint.nonfinite_entries(state)
    if bad:
        names = ", ".join(bad[:3]) + (" ..." if len(bad) > 3 else "")
        raise checkpoint.CheckpointError(f"{path}: non-finite parameters ({names}); refusing to use it")


def warm_start(path: Path, args: StageArgs) -> PolicyCheckpoint:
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
            own = " (its --leap-program or --pmtg.* options)" if key == "pmtg" else ""
            raise checkpoint.CheckpointError(
                f"{path} was trained with other --{key} settings than these; warm-start it with its own{own}"
            )
    mean = source.policy.get("normalizer", {}).get("mean") if isinstance(source.policy, dict) else None
    width = mean.shape[-1] if hasattr(mean, "shape") else None
    if width is not None and width != MentorEnv.obs_dim:
        raise checkpoint.CheckpointError(
            f"{path}: its policy reads {width} observations, this env gives {MentorEnv.obs_dim}"
        )
    source.trainer("cpu", config=args.trainer_config)  # raises if the networks differ
    return source


def with_own_noise(source: PolicyCheckpoint, args: StageArgs) -> PolicyCheckpoint:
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


def previous_result(args: StageArgs) -> PolicyCheckpoint | None:
    """The previous stage's result that stage 2 or 3 starts from (``None`` for stage 1 and the baseline).

    Raises:
        CheckpointError: It is missing, was trained for another final gap, or does not fit these
            options (:func:`warm_start`).
    """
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
    return warm_start(path, args)


def _trained_gap_size(config_path: Path) -> float | None:
    """The final gap [m] of the task a stage's ``config.json`` records (``None`` if it records none)."""
    try:
        saved = json.loads(config_path.read_text())["task"]
        return final_gap_size(config_from_dict(TaskConfig, saved, where=f"{config_path}: task"))
    except (OSError, ValueError, KeyError, TypeError, checkpoint.CheckpointError):
        return None
