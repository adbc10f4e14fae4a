"""How fast PPO learns to run on this robot when nothing is in the way.

Stage-1 policies reach the gap at about 1 m/s, and crossing 0.9 m needs a faster approach (the
paper's robot peaked at 3.2 m/s; ``python -m benchmarks.pmtg_sweep --motion leap`` shows the leap
from the 1 m/s trot falls 0.4 m short). This measures whether running speed itself is learned
here, and how fast, apart from the gap: the baseline task (no mentor; the reward is the progress
toward the track end, as in the paper) with its gap moved to the end of the track
(:mod:`train.flat_track`), so the first 5.9 m are flat, trained with PPO (the paper's
networks, the project's defaults but ``--init-noise-std``), ``--population`` members of
``--envs-per-member`` envs in one process.

Every ``--eval-every`` iterations and at the end, each member runs ``--eval-envs-per-member``
deterministic 4 s episodes from rest at x = 0: their mean speed (where the trunk got to, over
the time it took; an episode that reaches 5.9 m ends there), their peak speed (trunk x over 0.1 s
windows) and how they ended. Printed as a table per evaluation, and written with ``--json``::

    {"evaluations": [{"iteration": ..., "env_steps_per_member": ..., "mean_speed": ...,
                      "peak_speed": ..., "fell": ..., "reached_end": ...}, ...], ...}

Usage::

    python -m benchmarks.top_speed --iterations 300 --json top_speed.json
    python -m benchmarks.top_speed --iterations 2 --envs-per-member 8 --eval-envs-per-member 2
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch
import tyro

from train.flat_track import flat_task, speeds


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
    init_noise_std: float | tuple[float, ...] = 0.1
    """PPO's initial action std, one value or one per action (``--ppo.init-noise-std`` of ``train.stage``)."""
    device: str = "cpu"
    """Device: cpu or cuda:N."""
    seed: int = 0
    """Seed of the run."""
    json: Path | None = None
    """Also write the results to this JSON file."""


def run(args: Args) -> dict:
    """Train and evaluate; returns the evaluations and the run's settings."""
    from agile_newton.env import MentorEnv
    from agile_newton.learn import PPOConfig, make_trainer

    torch.set_num_threads(1)
    task = flat_task()
    env = MentorEnv(args.population * args.envs_per_member, population=args.population, task=task,
                    device=args.device, seed=args.seed)
    eval_env = MentorEnv(args.population * args.eval_envs_per_member, population=args.population,
                         task=task, device=args.device, seed=args.seed + 1000)
    trainer = make_trainer("ppo", env, config=PPOConfig(init_noise_std=args.init_noise_std), seed=args.seed)
    obs = env.reset(seed=args.seed)
    evaluations, start = [], time.perf_counter()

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
        print(
            f"it {iteration:4d}  steps/member {row['env_steps_per_member']:>9,}  "
            f"mean {row['mean_speed']:.2f} m/s  peak {row['peak_speed']:.2f} "
            f"(max {row['peak_speed_max']:.2f})  "
            f"fell {row['fell']:.0%}  reached 5.9 m {row['reached_end']:.0%}  {row['wall_s'] / 60:.1f} min",
            flush=True,
        )

    evaluate(0)
    train_returns = []
    for iteration in range(1, args.iterations + 1):
        obs, metrics = trainer.train_iteration(env, obs, seed=args.seed + iteration)
        train_returns.append(metrics["return_mean"].cpu().numpy().tolist())
        if iteration % args.eval_every == 0 or iteration == args.iterations:
            evaluate(iteration)
    return {"args": {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(args).items()},
            "evaluations": evaluations, "train_return": train_returns}


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    result = run(args)
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
