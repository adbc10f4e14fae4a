"""How fast PPO learns to run on this robot when nothing is in the way.

Stage-1 policies reach the gap at about 1 m/s, and crossing 0.9 m needs a faster approach (the
paper's robot peaked at 3.2 m/s; ``python -m benchmarks.pmtg_sweep --motion leap`` shows the leap
from the 1 m/s trot falls 0.4 m short). This measures whether running speed itself is learned
here, and how fast, apart from the gap: the baseline task (no mentor; the reward is the progress
toward the track end, as in the paper) with its gap moved to the end of the track
(:mod:`agile_newton.flat_track`), so the first 5.9 m are flat, trained with PPO (the paper's
networks, the project's defaults but ``--init-noise-std``), ``--population`` members of
``--envs-per-member`` envs in one process.

Every ``--eval-every`` iterations and at the end, each member runs ``--eval-envs-per-member``
deterministic 4 s episodes from rest at x = 0: their mean speed (where the trunk got to, over
the time it took; an episode that reaches 5.9 m ends there), their peak speed (trunk x over 0.1 s
windows) and how they ended. Printed as a table per evaluation, and written with ``--json``::

    {"evaluations": [{"iteration": ..., "env_steps_per_member": ..., "mean_speed": ...,
                      "peak_speed": ..., "fell": ..., "reached_end": ...}, ...],
     "train_return": [[per member] per iteration], "learning": {"kl": [[per member] ...], ...}, ...}

``learning`` holds the learner's own figures per iteration and member
(:data:`train.worker.LEARNING_METRICS`: learning rate, KL, entropy, losses, clip fraction, the
action std of the TG and the residual part).

With ``--out DIR`` the fastest member of the fastest evaluation is kept as ``DIR/best.pt``, a stage
result of the baseline stage that ``train.eval`` and ``train.stage --init-from`` read.
``--evaluate PATH`` runs such a file instead of training: ``--eval-envs-per-member``
deterministic episodes from rest, with ``mean_speed``, ``peak_speed`` and ``fell`` (the fraction
that fell) in its JSON.

``--pmtg`` takes a gait program (``--pmtg.leg-offsets``, ``--pmtg.gait``: the ``"pmtg"`` of a
``train.gait_search`` result) as the zero action; ``--ppo`` takes every PPO option.

Usage::

    python -m benchmarks.top_speed --iterations 300 --json top_speed.json --out runs/top_speed
    python -m benchmarks.top_speed --evaluate results/top_speed/best.pt --json speed.json
    python -m benchmarks.top_speed --iterations 2 --envs-per-member 8 --eval-envs-per-member 2
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
import tyro

from agile_newton.flat_track import flat_task, speeds
from agile_newton.learn import PPOConfig
from agile_newton.pmtg import PMTGConfig
from train.worker import LEARNING_METRICS


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the top-speed benchmark."""

    iterations: int = 300
    """PPO iterations (24 policy steps per env each)."""
    population: int = 2
    """Members (independent replicates of the same setting, each with its own seed stream)."""
    envs_per_member: int = 128
    """Training envs per member."""
    eval_envs_per_member: int = 1
    """Evaluation episodes per member. The course and the start are the same in every episode and
    the policy acts deterministically, so more episodes repeat the first."""
    eval_every: int = 50
    """Iterations between evaluations (and one at the end)."""
    ppo: PPOConfig = dataclasses.field(default_factory=lambda: PPOConfig(init_noise_std=0.1))
    """PPO hyperparameters (the project's defaults, but an initial action std of 0.1)."""
    pmtg: PMTGConfig = PMTGConfig()
    """Trajectory-generator settings, a gait program among them."""
    out: Path | None = None
    """Keep the fastest member as ``OUT/best.pt``."""
    evaluate: Path | None = None
    """Evaluate this stage result instead of training."""
    device: str = "cpu"
    """Device: cpu or cuda:N."""
    seed: int = 0
    """Seed of the run."""
    json: Path | None = None
    """Also write the results to this JSON file."""


def run(args: Args) -> dict:
    """Train and evaluate; returns the evaluations and the run's settings."""
    from agile_newton.env import MentorEnv
    from agile_newton.learn import make_trainer
    from agile_newton.sim import SimConfig
    from train import checkpoint
    from train.provenance import code_revision
    from train.stage_result import stage_result

    torch.set_num_threads(1)
    task = flat_task()
    if args.out is not None:
        checkpoint.check_writable(args.out)
    env = MentorEnv(
        args.population * args.envs_per_member,
        population=args.population,
        task=task,
        device=args.device,
        seed=args.seed,
        pmtg_config=args.pmtg,
    )
    eval_env = MentorEnv(
        args.population * args.eval_envs_per_member,
        population=args.population,
        task=task,
        device=args.device,
        seed=args.seed + 1000,
        pmtg_config=args.pmtg,
    )
    trainer = make_trainer("ppo", env, config=args.ppo, seed=args.seed)
    obs = env.reset(seed=args.seed)
    evaluations, start = [], time.perf_counter()
    fastest = {"mean_speed": -np.inf}
    code = code_revision()

    def keep_fastest(iteration: int, by_member: np.ndarray) -> None:
        member = int(np.argmax(by_member))
        if args.out is None or not by_member[member] > fastest["mean_speed"]:
            return
        fastest.update(mean_speed=float(by_member[member]), iteration=iteration, member=member)
        result = stage_result(
            algo="ppo",
            stage="baseline",
            course="gap",
            member=member,
            policy=trainer.member_state_dict(member),
            mentor=None,
            config=args.ppo,
            sim=SimConfig(),
            pmtg=args.pmtg,
            eval_return=float("nan"),
            code=code,
        )
        checkpoint.save(
            {**result, "mean_speed": fastest["mean_speed"], "iteration": iteration}, args.out / "best.pt"
        )

    def evaluate(iteration: int) -> None:
        s = speeds(trainer.act_deterministic, eval_env, seed=args.seed + 1000)
        row = {
            "iteration": iteration,
            "env_steps_per_member": env.total_env_steps // args.population,
            "wall_s": time.perf_counter() - start,
            **{key: float(np.mean(v)) for key, v in s.items()},
            "mean_speed_by_member": s["mean_speed"].reshape(args.population, -1).mean(1).tolist(),
            "peak_speed_max": float(np.max(s["peak_speed"])),
        }
        evaluations.append(row)
        keep_fastest(iteration, np.asarray(row["mean_speed_by_member"]))
        print(
            f"it {iteration:4d}  steps/member {row['env_steps_per_member']:>9,}  "
            f"mean {row['mean_speed']:.2f} m/s  peak {row['peak_speed']:.2f} "
            f"(max {row['peak_speed_max']:.2f})  "
            f"fell {row['fell']:.0%}  reached 5.9 m {row['reached_end']:.0%}  {row['wall_s'] / 60:.1f} min",
            flush=True,
        )

    evaluate(0)
    train_returns, learning = [], {key: [] for key in LEARNING_METRICS}
    for iteration in range(1, args.iterations + 1):
        obs, metrics = trainer.train_iteration(env, obs, seed=args.seed + iteration)
        train_returns.append(metrics["return_mean"].cpu().numpy().tolist())
        for key, values in learning.items():
            values.append(
                metrics[key].cpu().numpy().tolist() if key in metrics else [math.nan] * args.population
            )
        if iteration % args.eval_every == 0 or iteration == args.iterations:
            evaluate(iteration)
    return {
        "args": json.loads(json.dumps(dataclasses.asdict(args), default=str)),
        "evaluations": evaluations,
        "train_return": train_returns,
        "learning": learning,
        "fastest": {k: v for k, v in fastest.items() if k != "mean_speed" or np.isfinite(v)},
        "env_steps_per_member": env.total_env_steps // args.population,
        "wall_s": time.perf_counter() - start,
    }


def evaluate_file(args: Args) -> dict:
    """Run the stage result ``args.evaluate`` from rest on the flat track: its speeds."""
    from train.stage_result import load_checkpoint

    torch.set_num_threads(1)
    policy = load_checkpoint(args.evaluate)
    env = policy.env(args.eval_envs_per_member, task=flat_task(), device=args.device, seed=args.seed + 1000)
    trainer = policy.trainer(env.device)
    s = speeds(trainer.act_deterministic, env, seed=args.seed + 1000)
    return {
        "checkpoint": str(args.evaluate),
        "episodes": args.eval_envs_per_member,
        **{key: float(np.mean(value)) for key, value in s.items()},
        "mean_speed_by_episode": s["mean_speed"].tolist(),
        "peak_speed_by_episode": s["peak_speed"].tolist(),
    }


def main(argv: list[str] | None = None) -> None:
    import warp as wp

    from train.errors import INPUT_ERRORS, exit_on_error

    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    with exit_on_error(catch=INPUT_ERRORS):
        if args.evaluate is None:
            result = run(args)
        else:
            result = evaluate_file(args)
            print(
                f"{args.evaluate}: mean speed {result['mean_speed']:.2f} m/s, "
                f"peak {result['peak_speed']:.2f} m/s, fell {result['fell']:.0%} of "
                f"{result['episodes']} episodes from rest",
                flush=True,
            )
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
