"""Training throughput of a stage-1 population with 1 and with 2 workers, measured in one run.

The shape is the ``cpu`` pipeline preset's stage 1: 4 members x 128 envs, PPO with 24 steps
per env per iteration, the stage-1 task. For each worker count the population is built as
``python -m train.stage`` builds it (:class:`train.worker.WorkerGroup`, so 2 workers are two
Ray actors of one CPU each), trained for ``--warmup`` untimed and ``--iterations`` timed
iterations, then evaluated twice (``--eval-envs-per-member`` episodes per member on the end of
the curriculum; the first call builds the evaluation world, the second reuses it).

Beside each training figure the same run measures its ceiling: ``physics_steps_per_s``, the
policy env-steps per second of the same worlds (the stage-1 course, the worker's env count)
stepped by :meth:`agile_newton.sim.A1Sim.step` alone with a fixed action (the standing pose's
PD targets; no env, no learner), in as many processes at once as there are workers.
``physics_share`` is training env steps/s over that rate. ``machine_scaling`` is what the
machine gives right now: bare physics in 2 processes against 1 (the ceiling of ``speedup``).
With 1 worker (in process) the same figures are also taken in CPU time (``env_steps_per_cpu_s``,
``physics_steps_per_cpu_s``, ``physics_share_cpu``), which leave out the time other processes of a
shared machine hold the core.

Printed as a table and written with ``--json``::

    {"by_workers": {"1": {"env_steps_per_s": ..., "physics_steps_per_s": ...,
                          "physics_share": ..., "iteration_s": ..., ...}, "2": {...}},
     "speedup": ..., "machine_scaling": ...}

``evaluation_share`` is what one evaluation costs in a ``cpu``-preset stage, where every
member is evaluated every 40 iterations: ``evaluation_s / (40 * iteration_s + evaluation_s)``.

Usage::

    python -m benchmarks.training --json training.json
    python -m benchmarks.training --workers 1 --iterations 1 --envs-per-member 16
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import tyro

EVAL_EVERY = 40
"""Iterations between the evaluations of the ``cpu`` preset."""


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the training benchmark."""

    workers: tuple[int, ...] = (1, 2)
    """Worker counts to measure."""
    population: int = 4
    """Members."""
    envs_per_member: int = 128
    """Training envs per member."""
    eval_envs_per_member: int = 16
    """Evaluation episodes per member."""
    warmup: int = 1
    """Untimed iterations first (kernel loading, first episodes)."""
    iterations: int = 3
    """Timed iterations."""
    physics_steps: int = 48
    """Timed policy steps of the physics-only ceiling per process."""
    device: str = "cpu"
    """Device: cpu or cuda:N."""
    seed: int = 0
    """Seed of the run."""
    json: Path | None = None
    """Also write the results to this JSON file."""


def measure(args: Args, worker_count: int) -> dict[str, float]:
    """Train and evaluate the population with ``worker_count`` workers; the timings."""
    from agile_newton.learn import PPOConfig
    from agile_newton.pmtg import PMTGConfig
    from agile_newton.sim import SimConfig
    from agile_newton.task import MentorRanges, make_task
    from train.worker import WorkerGroup, WorkerSpec

    spec = WorkerSpec(
        algo="ppo",
        config=PPOConfig(num_steps_per_env=24),
        task=make_task("1", "gap"),
        sim=SimConfig(),
        pmtg=PMTGConfig(),
        device=args.device,
        seed=args.seed,
        envs_per_member=args.envs_per_member,
        eval_envs_per_member=args.eval_envs_per_member,
        first_member=0,
        member_count=args.population,
    )
    mentors = MentorRanges().sample(args.population, np.random.default_rng(args.seed))
    t0 = time.perf_counter()
    group = WorkerGroup(spec, population=args.population, mentors=mentors, worker_count=worker_count)
    try:
        group.call("start", args.seed)
        setup_s = time.perf_counter() - t0
        total = args.warmup + args.iterations
        for iteration in range(args.warmup):
            group.call("train_iteration", progress=iteration / total, seed=args.seed + iteration)
        steps, update_s = 0, 0.0
        t0, cpu0 = time.perf_counter(), time.process_time()
        for iteration in range(args.warmup, total):
            results = group.call("train_iteration", progress=iteration / total, seed=args.seed + iteration)
            steps += sum(int(r["env_steps"]) for r in results)
            update_s += max(float(r["update_s"]) for r in results)
        train_s = time.perf_counter() - t0
        train_cpu_s = time.process_time() - cpu0
        t0 = time.perf_counter()
        group.call("evaluate")
        first_eval_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        group.call("evaluate")
        eval_s = time.perf_counter() - t0
    finally:
        group.close()
    iteration_s = train_s / args.iterations
    return {
        "env_steps_per_s": steps / train_s,
        # in process only: Ray actors' CPU time is not this process's
        "env_steps_per_cpu_s": steps / train_cpu_s if worker_count == 1 else None,
        "iteration_s": iteration_s,
        "update_s": update_s / args.iterations,
        "setup_s": setup_s,
        "first_evaluation_s": first_eval_s,
        "evaluation_s": eval_s,
        "evaluation_share": eval_s / (EVAL_EVERY * iteration_s + eval_s),
    }


def _step_physics(num_envs: int, device: str, warmup: int, steps: int, barrier, queue) -> None:
    """One process of the physics-only ceiling: build the worlds, wait for the others, time ``steps``."""
    import warp as wp

    from agile_newton.course import read_course, scene_path
    from agile_newton.sim import A1Sim

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    sim = A1Sim(num_envs, device=device, course=read_course(scene_path("gap")))
    for _ in range(warmup):
        sim.step()
    wp.synchronize()
    barrier.wait()
    t0, cpu0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        sim.step()
    wp.synchronize()
    queue.put((time.perf_counter() - t0, time.process_time() - cpu0))


def physics_rate(args: Args, *, envs_per_process: int, processes: int) -> tuple[float, float]:
    """Policy env-steps/s of bare physics in ``processes`` processes at once, ``envs_per_process`` each.

    Returns:
        ``(per_s, per_cpu_s)``: on the wall clock (the slowest process) and per second of CPU time
        (each process's own, summed).
    """
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    barrier, queue = ctx.Barrier(processes), ctx.Queue()
    workers = [
        ctx.Process(
            target=_step_physics,
            args=(envs_per_process, args.device, max(1, args.warmup), args.physics_steps, barrier, queue),
        )
        for _ in range(processes)
    ]
    for w in workers:
        w.start()
    times = [queue.get() for _ in workers]
    for w in workers:
        w.join()
        if w.exitcode != 0:
            raise RuntimeError(f"a physics process failed with exit code {w.exitcode}")
    env_steps = processes * envs_per_process * args.physics_steps
    return env_steps / max(wall for wall, _ in times), env_steps / sum(cpu for _, cpu in times)


def run(args: Args) -> dict:
    """Measure every worker count; the result dictionary."""
    if min(args.population, args.envs_per_member, args.iterations, args.physics_steps) <= 0:
        raise ValueError("--population, --envs-per-member, --iterations and --physics-steps must be positive")
    from train.worker import split_members

    by_workers = {}
    for w in args.workers:
        training = measure(args, w)
        envs = max(len(r) for r in split_members(args.population, w)) * args.envs_per_member
        physics, physics_cpu = physics_rate(args, envs_per_process=envs, processes=w)
        by_workers[str(w)] = {
            **training,
            "physics_steps_per_s": physics,
            "physics_share": training["env_steps_per_s"] / physics,
            "physics_steps_per_cpu_s": physics_cpu,
        }
        if training["env_steps_per_cpu_s"] is not None:
            by_workers[str(w)]["physics_share_cpu"] = training["env_steps_per_cpu_s"] / physics_cpu
    result: dict = {
        "device": args.device,
        "population": args.population,
        "envs_per_member": args.envs_per_member,
        "num_steps_per_env": 24,
        "timed_iterations": args.iterations,
        "by_workers": by_workers,
    }
    if "1" in by_workers and "2" in by_workers:
        result["speedup"] = by_workers["2"]["env_steps_per_s"] / by_workers["1"]["env_steps_per_s"]
        result["machine_scaling"] = (
            by_workers["2"]["physics_steps_per_s"] / by_workers["1"]["physics_steps_per_s"]
        )
    return result


def format_table(result: dict) -> str:
    """The result as a plain-text table."""
    lines = [
        f"{result['population']} members x {result['envs_per_member']} envs, PPO, "
        f"{result['num_steps_per_env']} steps per env per iteration, "
        f"{result['timed_iterations']} timed iterations",
        f"{'workers':>7} {'env steps/s':>12} {'physics':>8} {'share':>6} {'cpu share':>9} "
        f"{'iteration [s]':>14} {'update [s]':>11} "
        f"{'eval (first) [s]':>17} {'eval [s]':>9} {'eval share':>11}",
    ]
    for workers, r in result["by_workers"].items():
        lines.append(
            f"{workers:>7} {r['env_steps_per_s']:12.0f} {r['physics_steps_per_s']:8.0f} "
            f"{r['physics_share']:6.2f} {r.get('physics_share_cpu', math.nan):9.2f} "
            f"{r['iteration_s']:14.2f} {r['update_s']:11.2f} "
            f"{r['first_evaluation_s']:17.1f} {r['evaluation_s']:9.1f} {r['evaluation_share']:11.1%}"
        )
    if "speedup" in result:
        lines.append(
            f"2 workers / 1 worker: {result['speedup']:.2f}x "
            f"(bare physics, 2 processes / 1: {result['machine_scaling']:.2f}x)"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    import warp as wp

    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    result = run(args)
    print(format_table(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
