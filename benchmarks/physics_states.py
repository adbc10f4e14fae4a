"""What one physics step costs in the states that training visits, against the standing world.

``benchmarks.training``'s ceiling steps the worlds with a fixed action: the standing pose's PD
targets. Training steps them with a policy that explores, so its robots swing their legs, hit
joint limits, stumble and fall, and each of those states costs MuJoCo Warp's solver more
iterations (on the CPU it iterates every world until the slowest one converges). This times
:meth:`agile_newton.sim.A1Sim.step` inside :class:`agile_newton.env.MentorEnv` (the stage-1 gap
course, ``--num-envs`` envs) after ``--settle-steps`` policy steps of each kind of action, and
the standing world of the ceiling beside them, in one run:

* ``stand``: TG amplitude 0 and no residuals, the standing pose;
* ``trot``: the zero action, the TG's trot;
* ``noise <std>``: the zero action plus Gaussian noise of that std on every action, as a new
  PPO policy acts (``--stds``).

Printed as a table of milliseconds per policy step and their ratio to the ceiling's::

    python -m benchmarks.physics_states
    python -m benchmarks.physics_states --num-envs 64 --settle-steps 5 --timed-steps 3
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import torch
import tyro
import warp as wp


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the physics-state benchmark."""

    num_envs: int = 512
    """Envs of the world (one training worker of 4 members x 128 envs)."""
    settle_steps: int = 60
    """Untimed policy steps of each action before it is timed."""
    timed_steps: int = 15
    """Timed policy steps of each action."""
    stds: tuple[float, ...] = (0.1, 0.5)
    """Exploration noise stds to time."""
    seed: int = 0
    """Seed of the noise and of the env."""
    json: Path | None = None
    """Also write the results to this JSON file."""


def run(args: Args) -> dict:
    """Time the ceiling's world and every action; milliseconds per policy step."""
    from agile_newton.course import read_course, scene_path
    from agile_newton.env import MentorEnv
    from agile_newton.pmtg import ACTION_DIM
    from agile_newton.sim import A1Sim
    from agile_newton.task import make_task

    torch.set_num_threads(1)
    n = args.num_envs
    ceiling = A1Sim(n, course=read_course(scene_path("gap")))
    for _ in range(args.settle_steps):
        ceiling.step()
    start = time.perf_counter()
    for _ in range(args.timed_steps):
        ceiling.step()
    result = {"num_envs": n, "ceiling_ms": (time.perf_counter() - start) / args.timed_steps * 1e3}
    del ceiling

    env = MentorEnv(n, task=make_task("1"), seed=args.seed)
    physics = env.sim.step
    spent = [0.0]

    def timed_physics() -> None:
        t = time.perf_counter()
        physics()
        spent[0] += time.perf_counter() - t

    env.sim.step = timed_physics
    generator = torch.Generator().manual_seed(args.seed)
    stand = torch.zeros(n, ACTION_DIM)
    stand[:, 1] = -1.0  # amplitude 0
    actions = {"stand": lambda: stand, "trot": lambda: torch.zeros(n, ACTION_DIM)}
    for std in args.stds:
        actions[f"noise {std:g}"] = lambda std=std: std * torch.randn(n, ACTION_DIM, generator=generator)
    rows = {}
    for name, act in actions.items():
        env.reset(seed=args.seed)
        for _ in range(args.settle_steps):
            env.step(act())
        spent[0] = 0.0
        start = time.perf_counter()
        for _ in range(args.timed_steps):
            env.step(act())
        step_ms = (time.perf_counter() - start) / args.timed_steps * 1e3
        physics_ms = spent[0] / args.timed_steps * 1e3
        rows[name] = {
            "physics_ms": physics_ms,
            "env_step_ms": step_ms,
            "physics_over_ceiling": physics_ms / result["ceiling_ms"],
        }
    result["actions"] = rows
    return result


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    result = run(args)
    print(
        f"{args.num_envs} envs; the ceiling's standing world: {result['ceiling_ms']:.0f} ms per policy step"
    )
    print(f"{'action':>10} {'physics [ms]':>13} {'env step [ms]':>14} {'physics / ceiling':>18}")
    for name, r in result["actions"].items():
        print(
            f"{name:>10} {r['physics_ms']:13.0f} {r['env_step_ms']:14.0f} {r['physics_over_ceiling']:18.2f}"
        )
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
