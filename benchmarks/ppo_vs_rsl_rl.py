"""Our PPO against rsl_rl's PPO on the same mentor task with the same budget of env steps.

Prints one JSON object on stdout. Both learners train one policy on ``num_envs`` envs of the same
task (same seed, same curriculum progress per iteration, the same PPO hyperparameters through
:func:`benchmarks.rsl_rl_env.runner_config`) for the same number of iterations of
``num_envs x num_steps_per_env`` env steps. For each it reports, per iteration, the env steps so
far and the mean return and success rate of the training episodes that ended in the iteration
(``null`` when none ended), the wall time, and the return and success rate of the deterministic
policy on the end state of the task's curriculum (one episode on each of ``eval_envs`` envs).

The networks differ by design: ours encodes the LiDAR and the proprioceptive inputs separately
before the policy and value heads; rsl_rl's are plain MLPs of the same head widths on the whole
observation.

Usage::

    python -m benchmarks.ppo_vs_rsl_rl
    python -m benchmarks.ppo_vs_rsl_rl --env-steps 1000000 --num-envs 512 --episode-seconds 4 --device cuda:0
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable

import torch
import tyro
import warp as wp

from agile_newton.learn import PPOConfig
from agile_newton.task import CourseName, Stage, TaskConfig, final_task, make_task


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the PPO comparison."""

    stage: Stage = "1"
    """Task of this stage (its curriculum runs over the budget); the default mentor guides it."""
    course: CourseName = "gap"
    """Course: gap or hurdle."""
    episode_seconds: float = 1.0
    """Time limit of an episode [s] (the paper's task: 4; shorter ones end more often in a short budget)."""
    num_envs: int = 16
    """Parallel envs of each learner."""
    env_steps: int = 4096
    """Budget of env steps per learner (rounded up to whole iterations)."""
    eval_envs: int = 4
    """Evaluation episodes per learner after training (0: no evaluation)."""
    device: str = "cpu"
    """Device for simulation and learning: cpu or cuda:N."""
    seed: int = 0
    """Seed of initialisation, exploration and course draws (the same for both learners)."""
    ppo: PPOConfig = dataclasses.field(default_factory=lambda: PPOConfig(num_steps_per_env=16))
    """PPO hyperparameters of both learners."""


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _task(args: Args) -> TaskConfig:
    return dataclasses.replace(make_task(args.stage, args.course), episode_seconds=args.episode_seconds)


def _make_env(args: Args, task: TaskConfig, num_envs: int, seed: int):
    from agile_newton.env import MentorEnv

    return MentorEnv(num_envs, task=task, device=args.device, seed=seed)


def _evaluate(args: Args, policy: Callable[[torch.Tensor], torch.Tensor]) -> dict[str, float]:
    from agile_newton.learn import run_first_episodes

    env = _make_env(args, final_task(_task(args)), args.eval_envs, args.seed + 1000)
    outcome = run_first_episodes(env, policy, horizon=env.max_episode_steps, seed=args.seed + 1000)
    stats = outcome.per_member(1)
    return {"eval_return": float(stats["return_mean"][0]), "eval_success": float(stats["success_rate"][0])}


def _point(env_steps: int, stats: dict) -> dict:
    return {"env_steps": env_steps, "train_return": _finite(float(stats["return_mean"])),
            "train_success": _finite(float(stats["success_rate"]))}


def train_ours(args: Args, iterations: int) -> dict:
    """Train :class:`agile_newton.learn.ppo.PPO` (population 1) and evaluate it."""
    from agile_newton.learn import PPOTrainer as PPO

    env = _make_env(args, _task(args), args.num_envs, args.seed)
    trainer = PPO.for_env(env, config=args.ppo, seed=args.seed)
    obs = env.reset(seed=args.seed)
    curve = []
    start = time.perf_counter()
    for iteration in range(iterations):
        env.set_progress(iteration / iterations)
        obs, metrics = trainer.train_iteration(env, obs)
        stats = {key: value[0] for key, value in metrics.items()}
        curve.append(_point(env.total_env_steps, stats))
    wall_s = time.perf_counter() - start
    result = {"curve": curve, "wall_s": wall_s, "env_steps_per_s": env.total_env_steps / wall_s}
    if args.eval_envs:
        result.update(_evaluate(args, trainer.act_deterministic))
    return result


def train_rsl_rl(args: Args, iterations: int) -> dict:
    """Train rsl_rl's PPO through its ``OnPolicyRunner`` and evaluate it."""
    from rsl_rl.runners import OnPolicyRunner
    from tensordict import TensorDict

    from benchmarks.rsl_rl_env import RslRlMentorEnv, runner_config

    torch.manual_seed(args.seed)
    env = RslRlMentorEnv(_make_env(args, _task(args), args.num_envs, args.seed), seed=args.seed)
    curve = []

    def record(runner: OnPolicyRunner, iteration: int, losses: dict, stats: dict) -> None:
        curve.append(_point(env.env.total_env_steps, env.episode_statistics()))
        env.env.set_progress((iteration + 1) / iterations)

    with contextlib.redirect_stdout(sys.stderr):  # the runner prints its models
        runner = OnPolicyRunner(env, runner_config(args.ppo), log_dir=None, device=str(env.device))
        runner.iteration_callbacks.append(record)
        start = time.perf_counter()
        runner.learn(iterations)
        wall_s = time.perf_counter() - start
        policy = runner.get_inference_policy(device=str(env.device))
    result = {"curve": curve, "wall_s": wall_s, "env_steps_per_s": env.env.total_env_steps / wall_s}
    if args.eval_envs:

        def act(obs: torch.Tensor) -> torch.Tensor:
            return policy(TensorDict({"policy": obs}, batch_size=[len(obs)]))

        with torch.inference_mode():
            result.update(_evaluate(args, act))
    return result


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    if args.num_envs <= 0 or args.env_steps <= 0 or args.eval_envs < 0:
        print("error: --num-envs and --env-steps must be positive, --eval-envs not negative", file=sys.stderr)
        raise SystemExit(2)
    wp.config.log_level = wp.LOG_WARNING
    warmup = _make_env(args, _task(args), 1, args.seed)
    warmup.step(torch.zeros(1, warmup.action_dim, device=warmup.device))  # load the kernels before any timing
    steps_per_iteration = args.num_envs * args.ppo.num_steps_per_env
    iterations = math.ceil(args.env_steps / steps_per_iteration)
    report = {
        "device": args.device,
        "stage": args.stage,
        "course": args.course,
        "episode_seconds": args.episode_seconds,
        "num_envs": args.num_envs,
        "num_steps_per_env": args.ppo.num_steps_per_env,
        "iterations": iterations,
        "env_steps": iterations * steps_per_iteration,
        "ours": train_ours(args, iterations),
        "rsl_rl": train_rsl_rl(args, iterations),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
