"""Where a CPU physics step goes, kernel by kernel.

Warp's CPU backend runs a kernel inside ``wp.launch`` in the calling thread, so the wall time
of each launch is the kernel's own time. This benchmark wraps ``wp.launch`` and
``wp.launch_tiled`` for the duration of the timed steps, adds up the time and the launches of
every kernel and sorts them into the stages of a physics step by the module that defines the
kernel (:data:`STAGES`). What is left of the step's wall time outside any kernel is Python:
launch set-up, array allocation and the solver's loop control.

Two states are profiled at ``--num-envs`` worlds (``--states``):

* ``gait``: the gait program of ``--gait`` as the zero action, from rest, on flat ground (the
  full physics step of :meth:`agile_newton.sim.A1Sim.step` under :class:`MentorEnv`'s PMTG);
* ``explore``: the same with uniform random policy actions in [-1, 1], the exploring robot of
  early training, which stumbles and falls.

Each state runs ``--warmup-steps`` untimed policy steps, then ``--policy-steps`` profiled
ones. Prints one JSON object: per state, the step's wall time per env-step, the solver's
iterations per physics step, and the stages and top kernels with their share of the wall time
and launches per physics step.

Usage::

    python -m benchmarks.physics_profile --num-envs 1024
    python -m benchmarks.physics_profile --num-envs 64 --policy-steps 2 --states gait
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Literal

import warp as wp

from agile_newton.sim import SimConfig
from benchmarks.cli import run_json_benchmark

State = Literal["gait", "explore"]

STAGES: tuple[tuple[str, str], ...] = (
    ("mujoco_warp._src.solver.linesearch", "solver: line search"),
    ("mujoco_warp._src.solver", "solver: iterations and set-up"),
    ("mujoco_warp._src.constraint", "constraint assembly"),
    ("mujoco_warp._src.collision", "collision (MuJoCo Warp)"),
    ("mujoco_warp._src.smooth", "smooth dynamics"),
    ("mujoco_warp._src.passive", "smooth dynamics"),
    ("mujoco_warp._src.forward", "smooth dynamics"),
    ("mujoco_warp._src.support", "smooth dynamics"),
    ("mujoco_warp._src.derivative", "smooth dynamics"),
    ("mujoco_warp._src.sensor", "sensors"),
    ("mujoco_warp", "MuJoCo Warp, other"),
    ("newton._src.geometry", "collision (Newton)"),
    ("newton._src.sim.collide", "collision (Newton)"),
    ("newton._src.solvers.mujoco", "Newton <-> MuJoCo Warp conversion"),
    ("newton", "Newton, other"),
    ("kernels.actuator", "PD and actuator (ours)"),
    ("agile_newton.sim", "overflow flags (ours)"),
    ("kernels.lidar", "LiDAR (ours)"),
    ("agile_newton", "env: PMTG, reward, observations (ours)"),
    ("kernels", "env: course (ours)"),
)
"""Prefixes of the kernel's ``module.kernel`` name and the stage they belong to; the first
prefix that matches wins (line-search kernels are named ``linesearch...`` in the solver)."""


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the physics profile."""

    num_envs: int = 1024
    """Number of batched envs (worlds)."""
    device: str = "cpu"
    """Warp device. On CUDA, launches are asynchronous: the figures are then launch costs only."""
    states: tuple[State, ...] = ("gait", "explore")
    """States to profile (see the module's help)."""
    policy_steps: int = 10
    """Profiled policy steps (of ``action_repeat`` physics steps each) per state."""
    warmup_steps: int = 20
    """Untimed policy steps before profiling: the gait gets going, the explorers stumble."""
    gait: Path = Path("results/gait/best.json")
    """Gait program (``train.gait_search``'s ``best.json``) run as the zero action."""
    top: int = 40
    """Kernels listed per state, by time."""
    json: Path | None = None
    """Also write the result to this file (MuJoCo Warp prints its solver warnings to stdout)."""
    seed: int = 0
    """Seed of the env and of the random actions."""
    sim: SimConfig = SimConfig()
    """Simulation settings; the graph is always off here, so that every launch is timed (a graph
    replays the same kernels without the Python around them)."""


def stage_of(name: str) -> str:
    """The stage of :data:`STAGES` that the kernel ``module.kernel`` belongs to."""
    for prefix, stage in STAGES:
        if name.startswith(prefix):
            return stage
    return "other"


def _kernel_name(kernel) -> str:
    module = getattr(getattr(kernel, "module", None), "name", "") or ""
    key = getattr(kernel, "key", None) or getattr(kernel, "__name__", repr(kernel))
    func = getattr(kernel, "func", None)
    if func is not None and getattr(func, "__module__", None):
        module = func.__module__
    # the solver's line search lives in solver.py; give it its own stage
    if module.endswith("._src.solver") and "linesearch" in key:
        module += ".linesearch"
    return f"{module}.{key}"


@contextlib.contextmanager
def kernel_timer(totals: dict[str, list[float]]) -> Iterator[None]:
    """Within the block, add each launch's wall time [s] and count to ``totals[name]``."""
    originals = {name: getattr(wp, name) for name in ("launch", "launch_tiled")}

    def timed(original: Callable) -> Callable:
        def launch(kernel, *args, **kwargs):
            start = time.perf_counter()
            result = original(kernel, *args, **kwargs)
            entry = totals[_kernel_name(kernel)]
            entry[0] += time.perf_counter() - start
            entry[1] += 1
            return result

        return launch

    for name, original in originals.items():
        setattr(wp, name, timed(original))
    try:
        yield
    finally:
        for name, original in originals.items():
            setattr(wp, name, original)


def profile_state(args: Args, state: State) -> dict:
    """Profile ``args.policy_steps`` policy steps of one state; the stages and top kernels."""
    import torch

    from agile_newton.env import MentorEnv
    from agile_newton.task import make_task
    from train.gait_search import load_program

    env = MentorEnv(
        args.num_envs,
        task=make_task("1"),
        device=args.device,
        seed=args.seed,
        pmtg_config=load_program(args.gait),
        sim_config=dataclasses.replace(args.sim, graph=False),
    )
    env.reset(seed=args.seed)
    generator = torch.Generator(device=env.device).manual_seed(args.seed)
    zero = torch.zeros(env.num_envs, env.action_dim, device=env.device)

    def action() -> torch.Tensor:
        if state == "gait":
            return zero
        return torch.rand(env.num_envs, env.action_dim, generator=generator, device=env.device) * 2.0 - 1.0

    for _ in range(args.warmup_steps):
        env.step(action())
    wp.synchronize()

    physics: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0])
    physics_s = 0.0
    step_s = 0.0
    sim_step = env.sim.step

    def profiled_sim_step() -> None:
        nonlocal physics_s
        start = time.perf_counter()
        with kernel_timer(physics):
            sim_step()
        wp.synchronize()
        physics_s += time.perf_counter() - start

    env.sim.step = profiled_sim_step
    try:
        for _ in range(args.policy_steps):
            a = action()
            start = time.perf_counter()
            env.step(a)
            wp.synchronize()
            step_s += time.perf_counter() - start
    finally:
        env.sim.step = sim_step

    physics_steps = args.policy_steps * env.sim.config.action_repeat
    env_steps = physics_steps * args.num_envs
    # every solver iteration starts with one line search: its most-launched kernel counts them
    solver_loops = max(
        (c for n, (_, c) in physics.items() if stage_of(n) == "solver: line search"), default=0
    )
    kernel_s = sum(t for t, _ in physics.values())
    stages: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0])
    for name, (t, count) in physics.items():
        stages[stage_of(name)][0] += t
        stages[stage_of(name)][1] += count
    stages["Python outside kernels"] = [physics_s - kernel_s, 0]

    def row(t: float, count: int) -> dict:
        return {
            "share": t / physics_s,
            "us_per_env_step": 1e6 * t / env_steps,
            "launches_per_physics_step": count / physics_steps,
        }

    top = sorted(physics.items(), key=lambda kv: -kv[1][0])[: args.top]
    return {
        "num_envs": args.num_envs,
        "policy_steps": args.policy_steps,
        "physics_us_per_env_step": 1e6 * physics_s / env_steps,
        "physics_steps_per_s": env_steps / physics_s,
        "policy_step_physics_share": physics_s / step_s,
        "launches_per_physics_step": sum(c for _, c in physics.values()) / physics_steps,
        "solver_loops_per_physics_step": solver_loops / physics_steps,
        "stages": {k: row(*v) for k, v in sorted(stages.items(), key=lambda kv: -kv[1][0])},
        "kernels": {k: row(*v) for k, v in top},
    }


def run(args: Args) -> dict:
    """Profile every state of ``args.states``."""
    if args.num_envs <= 0 or args.policy_steps <= 0 or args.warmup_steps < 0:
        raise ValueError("--num-envs and --policy-steps must be positive, --warmup-steps >= 0")
    return {"device": str(wp.get_device(args.device)), **{s: profile_state(args, s) for s in args.states}}


def main(argv: list[str] | None = None) -> None:
    run_json_benchmark(Args, run, doc=__doc__, argv=argv)


if __name__ == "__main__":
    main()
