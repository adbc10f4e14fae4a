"""Evaluate a trained policy with the paper's per-stage protocol.

Example::

    python -m train.eval --checkpoint runs/gap                # the run's stage-3 result
    python -m train.eval --checkpoint runs/gap/stage_1/best.pt --episodes 200 --json eval.json
    python -m train.eval --checkpoint runs/gap --stage 2 --course hurdle
    python -m train.eval --checkpoint runs/gap --friction 0.9      # on a floor of friction 0.9

Protocol (the end state of the stage's curriculum, :func:`~train.evaluation_task.evaluation_task`):
stage 1 has the gap at 2 m with mentor-target observations, stage 2 a gap start ~ U(2, 3) m with
mentor-target observations, stage 3 and the baseline a gap start ~ U(2, 3) m without them. Every
episode is the first episode of its own env; episodes run as parallel envs of one batched world,
in batches of at most ``--num-envs``. Beside success the results report the clean success (no toe on
the hurdle's top) and the median of the successes' centre-of-mass peak over the gap or hurdle.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import torch
import tyro

from agile_newton.contact import effective_friction
from agile_newton.episode_record import OUTCOMES
from agile_newton.task import CLEAR_MARGIN
from train import checkpoint as ckpt
from train.errors import INPUT_ERRORS, OutputError, exit_on_error
from train.evaluation_task import EpisodeOptions, evaluation_task
from train.provenance import CODE_KEY, describe
from train.record import EpisodeResults, run_episodes
from train.stage_result import PolicyCheckpoint, load_checkpoint


@dataclasses.dataclass(kw_only=True)
class EvalArgs(EpisodeOptions):
    """Options of an evaluation."""

    gap_size: float | None = None
    """Gap size [m] instead of the protocol's (0.9 m on the gap course): the cleared rate by gap size."""
    episodes: int = 100
    """Number of episodes (each the first episode of its own env)."""
    num_envs: int = 100
    """Most envs simulated at once; more episodes run in several batches."""
    json: Path | None = None
    """Also write the results as JSON to this file."""
    action_noise: float = 0.0
    """Std of Gaussian noise added to the policy's mean action (action units, before the env's clip
    to [-1, 1]), drawn from --seed: how the policy holds up under noise like training's. 0
    evaluates the deterministic policy."""
    friction: float | None = None
    """Sliding friction of every shape, robot and course (so of every contact) [-]: the result on a
    floor of this friction. Default: the friction it was trained with (0.5)."""
    program_alone: bool = False
    """Act with the zero action instead of the policy's (``--action-noise`` still added): the
    checkpoint's PMTG and leap program alone, on its env, the floor its policy trained from."""


def summarize(results: EpisodeResults) -> dict[str, float | int]:
    """Rates of each outcome and the mean return and forward speed of a set of episodes.

    Returns:
        ``episodes``, ``success_rate``, ``fell_into_gap_rate``, ``fell_over_rate``,
        ``nonfinite_rate``, ``overflow_rate``, ``timeout_rate`` (fractions that sum to 1), ``mean_return``,
        ``std_return``, ``mean_forward_speed`` [m/s], ``mean_length`` [policy steps],
        ``reached_gap_rate`` and ``crossed_gap_rate`` (episodes whose trunk got to the gap's
        near edge, and past its far edge, whatever the outcome), ``cleared_gap_rate`` (the trunk
        got :data:`~agile_newton.task.CLEAR_MARGIN` past the far edge and the episode did not end
        in a fall: a success or a timeout), ``mean_max_x`` [m], ``nonfinite_action_steps``
        and ``nonfinite_action_episodes`` (policy steps, and episodes, with a NaN or infinite
        action; the env acts on such an action as if it were finite), ``clean_success_rate``
        (successes in which no toe touched the hurdle's top; on the gap course the success rate),
        ``hurdle_touch_rate`` (episodes in which one did) and ``median_com_peak`` [m] (the median
        over the successes of the robot's centre-of-mass peak height while over the gap or hurdle;
        ``None`` without a success).
    """
    n = len(results.outcome)
    summary: dict[str, float | int] = {"episodes": n}
    for i, name in enumerate(OUTCOMES):
        summary[f"{name}_rate"] = float(np.mean(results.outcome == i))
    summary["mean_return"] = float(np.mean(results.episode_return))
    summary["std_return"] = float(np.std(results.episode_return))
    summary["mean_forward_speed"] = float(np.mean(results.mean_forward_speed))
    summary["mean_length"] = float(np.mean(results.length))
    summary["reached_gap_rate"] = float(np.mean(results.max_x >= results.gap_start))
    summary["crossed_gap_rate"] = float(np.mean(results.max_x >= results.gap_start + results.gap_size))
    ended_badly = ("fell_into_gap", "fell_over", "nonfinite", "overflow")
    fell = np.isin(results.outcome, [OUTCOMES.index(o) for o in ended_badly])
    cleared = (results.max_x >= results.gap_start + results.gap_size + CLEAR_MARGIN) & ~fell
    summary["cleared_gap_rate"] = float(np.mean(cleared))
    summary["mean_max_x"] = float(np.mean(results.max_x))
    summary["nonfinite_action_steps"] = int(np.sum(results.nonfinite_actions))
    summary["nonfinite_action_episodes"] = int(np.count_nonzero(results.nonfinite_actions))
    success = results.outcome == OUTCOMES.index("success")
    summary["clean_success_rate"] = float(np.mean(success & ~results.hurdle_touched))
    summary["hurdle_touch_rate"] = float(np.mean(results.hurdle_touched))
    peaks = results.com_peak[success & np.isfinite(results.com_peak)]
    summary["median_com_peak"] = float(np.median(peaks)) if peaks.size else None
    return summary


def with_friction(policy: PolicyCheckpoint, friction: float) -> PolicyCheckpoint:
    """``policy`` with every shape's sliding friction, robot and course, at ``friction``."""
    sim = policy.sim
    return dataclasses.replace(
        policy,
        sim=dataclasses.replace(
            sim,
            robot_contact=dataclasses.replace(sim.robot_contact, mu=float(friction)),
            course_contact=dataclasses.replace(sim.course_contact, mu=float(friction)),
        ),
    )


def evaluate(args: EvalArgs) -> dict:
    """Run the evaluation ``args`` describe.

    Returns:
        The :func:`summarize` figures plus what was evaluated: ``checkpoint``, ``algo``,
        ``trained_stage``, ``stage`` (protocol), ``course``, ``gap_start_range``, ``gap_size``,
        ``mentor_target_observed``, ``episode_seconds``, ``action_noise``, ``program_alone``,
        ``friction`` (of every contact), ``seed`` and ``code``
        (the revision of the code that trained it, :func:`~train.checkpoint.recorded_code`;
        ``None`` for results of versions that did not record it); and ``per_episode``, a list of
        ``gap_start`` [m], ``outcome``, ``return``, ``length`` [policy steps], ``max_x`` [m],
        ``hurdle_touched`` and ``com_peak`` [m] (``None`` if never over the gap) per episode.

    Raises:
        ValueError: Bad options.
        CheckpointError: Missing or unreadable checkpoint.
    """
    if args.episodes <= 0:
        raise ValueError(f"--episodes must be positive, got {args.episodes}")
    if args.num_envs <= 0:
        raise ValueError(f"--num-envs must be positive, got {args.num_envs}")
    if not (math.isfinite(args.action_noise) and args.action_noise >= 0.0):
        raise ValueError(f"--action-noise must be a finite std >= 0, got {args.action_noise}")
    if args.friction is not None and not (math.isfinite(args.friction) and args.friction >= 0.0):
        raise ValueError(f"--friction must be a finite coefficient >= 0, got {args.friction}")
    policy = load_checkpoint(args.checkpoint, stage=args.stage, member=args.member)
    if args.friction is not None:
        policy = with_friction(policy, args.friction)
    code = ckpt.recorded_code(policy.path)
    if args.json is not None:
        ckpt.check_writable(args.json.parent, what="--json directory")
    stage = args.stage or policy.stage
    course = args.course or policy.course
    task = evaluation_task(stage, course, gap_size=args.gap_size, episode_seconds=args.episode_seconds)
    batch = min(args.episodes, args.num_envs)
    batches = math.ceil(args.episodes / batch)
    env = policy.env(batch, task=task, device=args.device, seed=args.seed)
    trainer = policy.trainer(env.device)
    act = trainer.act_deterministic
    if args.program_alone:

        def act(obs: torch.Tensor) -> torch.Tensor:
            return torch.zeros(obs.shape[0], env.action_dim, device=obs.device)

    if args.action_noise > 0.0:
        noise = torch.Generator(device=env.device).manual_seed(args.seed)
        policy_mean = act

        def act(obs: torch.Tensor) -> torch.Tensor:
            mean = policy_mean(obs)
            return mean + args.action_noise * torch.randn(
                mean.shape, generator=noise, device=mean.device
            )

    parts = [
        run_episodes(
            env,
            act,
            seed=args.seed + b,
            desc=f"eval batch {b + 1}/{batches} ({batch} envs)",
        )
        for b in range(batches)
    ]
    results = EpisodeResults.concatenate(parts).take(args.episodes)
    return {
        "checkpoint": str(policy.path),
        "member": policy.member,
        "algo": policy.algo,
        "trained_stage": policy.stage,
        "stage": stage,
        "course": course,
        "gap_start_range": [task.gap_start.low, task.gap_start.high.end],
        "gap_size": task.gap_size.low,
        "mentor_target_observed": task.dropout.end < 0.5 and task.use_mentor,
        "episode_seconds": task.episode_seconds,
        "action_noise": args.action_noise,
        "program_alone": args.program_alone,
        "friction": effective_friction(policy.sim.robot_contact, policy.sim.course_contact),
        "seed": args.seed,
        CODE_KEY: code,
        **summarize(results),
        "per_episode": [
            {
                "gap_start": round(float(g), 6),
                "outcome": OUTCOMES[o],
                "return": float(r),
                "length": int(n),
                "max_x": float(x),
                "hurdle_touched": bool(t),
                "com_peak": None if math.isnan(c) else round(float(c), 4),
            }
            for g, o, r, n, x, t, c in zip(
                results.gap_start,
                results.outcome,
                results.episode_return,
                results.length,
                results.max_x,
                results.hurdle_touched,
                results.com_peak,
                strict=True,
            )
        ],
    }


def format_table(result: dict) -> str:
    """The evaluation result as a printable table."""
    lo, hi = result["gap_start_range"]
    peak = result.get("median_com_peak")
    rows = [
        (
            "checkpoint",
            f"{result['checkpoint']} ({result['algo']}, stage {result['trained_stage']}, "
            f"member {result['member']})",
        ),
        ("commit", describe(result.get(CODE_KEY))),
        (
            "protocol",
            f"stage {result['stage']}, {result['course']} course: gap {result['gap_size']:.2f} m "
            f"starting at {lo:.2f}-{hi:.2f} m, mentor target "
            f"{'observed' if result['mentor_target_observed'] else 'not observed'}",
        ),
        ("episodes", f"{result['episodes']} of at most {result['episode_seconds']:g} s"),
        ("floor", f"friction {result['friction']:g}, action noise {result['action_noise']:g}"),
        ("actions", "zero: the program alone" if result.get("program_alone") else "the policy's"),
        ("success", f"{100 * result['success_rate']:5.1f} %"),
        (
            "clean success",
            f"{100 * result['clean_success_rate']:5.1f} % (no toe on the hurdle's top; "
            f"{100 * result['hurdle_touch_rate']:.1f} % of the episodes touched it)",
        ),
        ("median CoM peak", "-" if peak is None else f"{peak:.3f} m (over the gap, of the successes)"),
        ("fell into gap", f"{100 * result['fell_into_gap_rate']:5.1f} %"),
        ("fell over", f"{100 * result['fell_over_rate']:5.1f} %"),
        ("non-finite", f"{100 * result['nonfinite_rate']:5.1f} %"),
        ("overflow", f"{100 * result['overflow_rate']:5.1f} % (a full solver buffer)"),
        ("timeout", f"{100 * result['timeout_rate']:5.1f} %"),
        ("mean return", f"{result['mean_return']:.3f} (std {result['std_return']:.3f})"),
        ("mean fwd speed", f"{result['mean_forward_speed']:.3f} m/s"),
        ("reached gap", f"{100 * result['reached_gap_rate']:5.1f} % (trunk at the near edge)"),
        ("crossed gap", f"{100 * result['crossed_gap_rate']:5.1f} % (trunk past the far edge)"),
        ("cleared gap", f"{100 * result['cleared_gap_rate']:5.1f} % (0.5 m past the far edge, no fall)"),
        ("mean max x", f"{result['mean_max_x']:.2f} m"),
        (
            "non-finite act",
            f"{result['nonfinite_action_steps']} steps in {result['nonfinite_action_episodes']} episodes",
        ),
    ]
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def main(argv: list[str] | None = None) -> None:
    """Command line: evaluate a stage result, print the table and optionally write it as JSON."""
    import warp as wp

    args = tyro.cli(EvalArgs, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    with exit_on_error(catch=INPUT_ERRORS):
        result = evaluate(args)
    print(format_table(result), flush=True)  # before the JSON: a failed write must not lose the results
    if args.json is not None:
        with exit_on_error(catch=INPUT_ERRORS):
            try:
                ckpt.save_json(result, args.json)
            except OSError as exc:
                raise OutputError(f"cannot write {args.json}: {exc.strerror or exc}") from None


if __name__ == "__main__":
    main()
