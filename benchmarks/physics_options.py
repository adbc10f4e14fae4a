"""The physics step under other :class:`~agile_newton.sim.SimConfig` options, A/B in one run.

Every variant of ``--variants`` is a set of ``SimConfig`` fields changed from the defaults
(:data:`VARIANTS`; ``a+b`` combines two). One :class:`~agile_newton.env.MentorEnv` per variant
is built at ``--num-envs`` worlds, all with the same seed and the gait program of ``--gait``;
then all are stepped in turn, one policy step each and the order rotated every round, with the
same actions, so that every variant sees the same load of the machine. Only the physics part
of the policy step (:meth:`A1Sim.step`) is timed, on the wall clock and in this thread's CPU
time (Warp's CPU kernels run in the calling thread).

States (``--states``): ``gait`` runs the gait program (zero actions) from rest; ``explore``
adds uniform random actions in [-1, 1], so the robots stumble and fall, as early in training.

What a variant costs in fidelity is measured on the same runs: after the gait's steps, how
far each world's trunk is from where the default put it (median and 90th percentile over the
worlds [m]), and the mean forward speed of the gait [m/s]. The MuJoCo C reference
(:func:`benchmarks.throughput.measure_mujoco_c`, one A1 standing, a Python PD loop) is timed
with the default options and with the variant's, so the rate over MuJoCo C is given both ways.

Usage::

    python -m benchmarks.physics_options --num-envs 1024
    python -m benchmarks.physics_options --num-envs 64 --variants euler cg --rounds 2
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Literal

import numpy as np
import warp as wp

from agile_newton.sim import SimConfig
from benchmarks.cli import run_json_benchmark

VARIANTS: dict[str, dict] = {
    "default": {},
    "implicitfast": {"integrator": "implicitfast"},
    "passive_forces": {"passive_forces": True},
    "no_graph": {"graph": False},
    "before": {"integrator": "implicitfast", "passive_forces": True, "graph": False},
    "cg": {"solver": "cg"},
    "elliptic": {"cone": "elliptic"},
    "sparse": {"jacobian": "sparse"},
    "iterations_10": {"iterations": 10},
    "iterations_4": {"iterations": 4},
    "ls_iterations_10": {"ls_iterations": 10},
    "ls_iterations_4": {"ls_iterations": 4},
    "tolerance_1e-6": {"tolerance": 1e-6},
    "tolerance_1e-4": {"tolerance": 1e-4},
    "mujoco_contacts": {"use_mujoco_contacts": True},
}
"""Named changes of :class:`SimConfig` fields; a variant ``a+b`` applies both."""

State = Literal["gait", "explore"]


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the physics-options A/B."""

    num_envs: int = 1024
    """Number of batched envs (worlds) per variant."""
    device: str = "cpu"
    """Warp device."""
    variants: tuple[str, ...] = tuple(VARIANTS)
    """Variants to compare with the defaults (names of :data:`VARIANTS`, ``a+b`` for both)."""
    states: tuple[State, ...] = ("gait", "explore")
    """States to time (see the module's help)."""
    rounds: int = 10
    """Timed policy steps of every variant per state."""
    warmup_steps: int = 20
    """Untimed policy steps of every variant before timing (the gait gets going)."""
    reference_steps: int = 20000
    """Timed 1 ms steps of the MuJoCo C reference per option set; 0 skips it."""
    gait: Path = Path("results/gait/best.json")
    """Gait program (``train.gait_search``'s ``best.json``) run as the zero action."""
    json: Path | None = None
    """Also write the result to this file (MuJoCo Warp prints its solver warnings to stdout)."""
    seed: int = 0
    """Seed of the envs and of the random actions."""


def variant_config(name: str) -> SimConfig:
    """The :class:`SimConfig` of a variant name (``a+b`` applies both changes)."""
    fields: dict = {}
    for part in name.split("+"):
        if part not in VARIANTS:
            raise ValueError(f"unknown variant {part!r}; known: {', '.join(VARIANTS)}")
        fields |= VARIANTS[part]
    return dataclasses.replace(SimConfig(), **fields)


def _mujoco_options(config: SimConfig) -> tuple:
    """What the MuJoCo C reference takes of a config: its solver options and passive forces."""
    return tuple(config.solver_options().items()) + (config.passive_forces,)


def time_state(args: Args, state: State, names: list[str]) -> dict:
    """Step one env per variant in turn; per variant the rates and the fidelity figures."""
    import torch

    from agile_newton.env import MentorEnv
    from agile_newton.search.program_file import load_program
    from agile_newton.task import make_task

    pmtg = load_program(args.gait)
    envs = {
        name: MentorEnv(
            args.num_envs,
            task=make_task("1"),
            device=args.device,
            seed=args.seed,
            pmtg_config=pmtg,
            sim_config=variant_config(name),
        )
        for name in names
    }
    for env in envs.values():
        env.reset(seed=args.seed)
    any_env = next(iter(envs.values()))
    generator = torch.Generator(device=any_env.device).manual_seed(args.seed)
    shape = (args.num_envs, any_env.action_dim)
    wall = {name: [] for name in names}
    cpu = {name: [] for name in names}
    start_x = {name: wp.to_torch(env.sim.body_q)[:, 0, 0].clone() for name, env in envs.items()}

    for step in range(-args.warmup_steps, args.rounds):
        if state == "gait":
            action = torch.zeros(shape, device=any_env.device)
        else:
            action = torch.rand(shape, generator=generator, device=any_env.device) * 2.0 - 1.0
        order = names[step % len(names) :] + names[: step % len(names)]
        for name in order:
            env = envs[name]
            sim_step = env.sim.step
            timing = {}

            def timed_step(sim_step=sim_step, timing=timing) -> None:
                wp.synchronize()
                wall0, cpu0 = time.perf_counter(), time.thread_time()
                sim_step()
                wp.synchronize()
                timing["wall"], timing["cpu"] = time.perf_counter() - wall0, time.thread_time() - cpu0

            env.sim.step = timed_step
            try:
                env.step(action)
            finally:
                env.sim.step = sim_step
            if step >= 0:
                wall[name].append(timing["wall"])
                cpu[name].append(timing["cpu"])

    env_steps = args.num_envs * any_env.sim.config.action_repeat
    trunk = {name: wp.to_torch(env.sim.body_q)[:, 0, :3].clone() for name, env in envs.items()}
    steps = args.warmup_steps + args.rounds
    duration = steps * any_env.sim.policy_dt
    result = {}
    for name in names:
        ratios = np.asarray(wall["default"]) / np.asarray(wall[name])
        result[name] = {
            "physics_steps_per_s": env_steps * len(wall[name]) / sum(wall[name]),
            "physics_steps_per_cpu_s": env_steps * len(cpu[name]) / sum(cpu[name]),
            "over_default": float(np.median(ratios)),
            "over_default_quartiles": [float(q) for q in np.percentile(ratios, [25, 75])],
            "over_default_cpu": sum(cpu["default"]) / sum(cpu[name]),
        }
        if state == "gait":  # explorers fall and reset at different steps: no trajectory to compare
            distance = torch.linalg.norm(trunk[name] - trunk["default"], dim=1).cpu().numpy()
            result[name]["trunk_from_default_m"] = {
                "median": float(np.median(distance)),
                "p90": float(np.percentile(distance, 90)),
            }
            result[name]["mean_speed_mps"] = float((trunk[name][:, 0] - start_x[name]).mean()) / duration
    return result


def run(args: Args) -> dict:
    """Time every state of ``args.states``, then the MuJoCo C reference per option set."""
    if args.num_envs <= 0 or args.rounds <= 0 or args.warmup_steps < 0:
        raise ValueError("--num-envs and --rounds must be positive, --warmup-steps >= 0")
    names = ["default"] + [n for n in args.variants if n != "default"]
    configs = {name: variant_config(name) for name in names}
    result: dict = {
        "device": str(wp.get_device(args.device)),
        "num_envs": args.num_envs,
        "variants": {name: VARIANTS.get(name, name) for name in names},
    }
    for state in args.states:
        result[state] = time_state(args, state, names)
    if args.reference_steps > 0:
        from benchmarks.throughput import measure_mujoco_c

        reference = {}
        for name, config in configs.items():
            if name == "default" or _mujoco_options(config) != _mujoco_options(SimConfig()):
                reference[name] = measure_mujoco_c(args.reference_steps, config=config)
        result["mujoco_c_steps_per_s"] = reference
        for state in args.states:
            for name in names:
                rate = result[state][name]["physics_steps_per_s"]
                result[state][name]["over_mujoco_c_default"] = rate / reference["default"]
                result[state][name]["over_mujoco_c_same_options"] = rate / reference.get(
                    name, reference["default"]
                )
    return result


def main(argv: list[str] | None = None) -> None:
    run_json_benchmark(Args, run, doc=__doc__, argv=argv)


if __name__ == "__main__":
    main()
