"""Where :meth:`MentorEnv.step` goes beside its physics, term by term.

The named terms of the env's step (:data:`TERMS`: the action, the physics, the sensors, the reward,
the terminations, the statistics, the observations with the LiDAR, the info, the resets) are
wrapped for the timed steps; each adds up its own time, the time of the terms it calls taken out,
so that the terms add up to the step. Times are in this thread's CPU time (Warp's CPU kernels and
torch, pinned to one thread here, run in it: the other processes of a shared machine stay out) and
on the wall clock. What the step spends outside every term is ``step (rest)``: the info dict and
the step's own lines. ``physics`` is :meth:`agile_newton.sim.A1Sim.step`, the graph of 10 physics
steps.

Prints one JSON object: per term its CPU and wall time per env-step [us] and its share of the
step's CPU time, sorted by CPU time; the step's and the physics' time per env-step, and
``env_over_physics``, the physics' CPU time over the step's (1 would be a step that costs
nothing beyond its physics).

Usage::

    python -m benchmarks.env_profile --num-envs 1024
    python -m benchmarks.env_profile --num-envs 1024 \
        --leap-program results/score_success/search_0.9_success/best.json
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Iterator
from pathlib import Path

import torch
import warp as wp

from agile_newton.sim import SimConfig
from benchmarks.cli import run_json_benchmark

TERMS: tuple[tuple[str, str, str], ...] = (
    ("env", "step", "step (rest)"),
    ("env", "_clean_action", "action check"),
    ("env", "_draw_dropout", "dropout draw"),
    ("env", "_act", "action: PMTG (and leap act)"),
    ("pmtg", "step", "PMTG"),
    ("sim", "step", "physics"),
    ("sensors", "read", "sensors: IMU, encoders, feet, odometry"),
    ("env", "_trunk", "trunk"),
    ("env", "_sense_leap", "leap sense"),
    ("env", "_compute_reward", "reward"),
    ("env_module", "check_termination", "terminations"),
    ("statistics", "update", "statistics: update"),
    ("env", "_in_flight", "statistics: foot contacts"),
    ("statistics", "tally", "statistics: tally"),
    ("env", "_write_observations", "observations"),
    ("lidar", "compute", "LiDAR scan"),
    ("sensors", "scan", "sensors: LiDAR edges"),
    ("env", "_move_gap_levels", "gap levels"),
    ("env", "_episode_info", "info: episode figures"),
    ("env", "_reset_done", "reset: done envs"),
    ("env", "_reset_masked", "reset: layout, robots, task state"),
    ("physics_draws", "draw", "reset: physics draws"),
    ("solver", "notify_model_changed", "reset: solver notified"),
)
"""``(owner, attribute, name)`` of every timed term; the owner is an attribute of the env (or the
env itself, or ``env_module`` for :mod:`agile_newton.env`'s functions)."""


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the env profile."""

    num_envs: int = 1024
    """Number of batched envs."""
    device: str = "cpu"
    """Warp device (on CUDA, launches are asynchronous: the figures are then launch costs only)."""
    policy_steps: int = 10
    """Profiled policy steps."""
    warmup_steps: int = 30
    """Untimed policy steps first (kernel loading, the graph's capture, the robots' drop)."""
    leap_program: Path | None = None
    """A leap program file to run under the random actions (:func:`agile_newton.search.prior_config`);
    none: the plain PMTG, as ``benchmarks.throughput`` steps it."""
    seed: int = 0
    """Seed of the env and of the random actions."""
    json: Path | None = None
    """Also write the result to this file."""
    sim: SimConfig = SimConfig()
    """Simulation settings."""


class TermTimer:
    """Each wrapped term's own CPU and wall time (its callees' taken out), summed over calls."""

    def __init__(self):
        self.cpu: dict[str, float] = {}
        self.wall: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._stack: list[list[float]] = []

    def wrap(self, name: str, fn):
        def timed(*args, **kwargs):
            self._stack.append([0.0, 0.0])
            cpu0, wall0 = time.thread_time(), time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                if name == "physics":
                    wp.synchronize()
                cpu, wall = time.thread_time() - cpu0, time.perf_counter() - wall0
                inner_cpu, inner_wall = self._stack.pop()
                self.cpu[name] = self.cpu.get(name, 0.0) + cpu - inner_cpu
                self.wall[name] = self.wall.get(name, 0.0) + wall - inner_wall
                self.calls[name] = self.calls.get(name, 0) + 1
                if self._stack:
                    self._stack[-1][0] += cpu
                    self._stack[-1][1] += wall

        return timed

    def clear(self) -> None:
        self.cpu.clear()
        self.wall.clear()
        self.calls.clear()


@contextlib.contextmanager
def timed_terms(env, timer: TermTimer) -> Iterator[None]:
    """Within the block, the terms of :data:`TERMS` of ``env`` add their times to ``timer``."""
    import agile_newton.env as env_module

    owners = {
        "env": env,
        "env_module": env_module,
        "pmtg": env.pmtg,
        "sim": env.sim,
        "sensors": env.sensors,
        "statistics": env.statistics,
        "lidar": env.lidar,
        "physics_draws": env.physics,
        "solver": env.sim.solver,
    }
    patched = []
    for owner_name, attribute, name in TERMS:
        owner = owners[owner_name]
        original = getattr(owner, attribute)
        in_dict = owner is env_module or attribute in vars(owner)
        patched.append((owner, attribute, original, in_dict))
        setattr(owner, attribute, timer.wrap(name, original))
    try:
        yield
    finally:
        for owner, attribute, original, in_dict in reversed(patched):
            if in_dict:
                setattr(owner, attribute, original)
            else:
                delattr(owner, attribute)


def run(args: Args) -> dict:
    """Profile the env's step; the result dictionary."""
    if args.num_envs <= 0 or args.policy_steps <= 0:
        raise ValueError("--num-envs and --policy-steps must be positive")
    from agile_newton.env import MentorEnv
    from agile_newton.pmtg import PMTGConfig

    torch.set_num_threads(1)
    pmtg = PMTGConfig()
    if args.leap_program is not None:
        from agile_newton.search.program_file import prior_config

        pmtg = prior_config(args.leap_program)
    env = MentorEnv(args.num_envs, device=args.device, sim_config=args.sim, pmtg_config=pmtg, seed=args.seed)
    env.reset(seed=args.seed)
    generator = torch.Generator(device=env.device).manual_seed(args.seed)

    def step():
        action = torch.rand(env.num_envs, env.action_dim, generator=generator, device=env.device) * 2.0 - 1.0
        return env.step(action)

    for _ in range(args.warmup_steps):
        step()
    timer = TermTimer()
    resets = 0
    with timed_terms(env, timer):
        for _ in range(args.policy_steps):
            _, _, terminated, truncated, _ = step()
            resets += int((terminated | truncated).sum())
    wp.synchronize()
    per = 1e6 / (args.num_envs * args.policy_steps)  # [s] -> [us per env-step]
    step_cpu = sum(timer.cpu.values())
    terms = {
        name: {
            "cpu_us": timer.cpu[name] * per,
            "wall_us": timer.wall[name] * per,
            "cpu_share": timer.cpu[name] / step_cpu,
            "calls_per_step": timer.calls[name] / args.policy_steps,
        }
        for name in sorted(timer.cpu, key=timer.cpu.get, reverse=True)
    }
    physics_cpu = timer.cpu["physics"]
    return {
        "device": str(wp.get_device(args.device)),
        "num_envs": args.num_envs,
        "policy_steps": args.policy_steps,
        "leap_program": None if args.leap_program is None else str(args.leap_program),
        "resets_per_step": resets / args.policy_steps,
        "step_cpu_us": step_cpu * per,
        "step_wall_us": sum(timer.wall.values()) * per,
        "physics_cpu_us": physics_cpu * per,
        "beyond_physics_cpu_us": (step_cpu - physics_cpu) * per,
        "env_over_physics": physics_cpu / step_cpu,
        "terms": terms,
    }


def main(argv: list[str] | None = None) -> None:
    run_json_benchmark(Args, run, doc=__doc__, argv=argv)


if __name__ == "__main__":
    main()
