"""Throughput of the batched A1 simulation, against PyBullet and MuJoCo C on the same machine.

Prints one JSON object on stdout. Every figure is timed in this run:

* ``physics_steps_per_s``: env-steps per second of the full physics step (PD, 10 actuator
  substeps, Newton step), timed through :meth:`agile_newton.sim.A1Sim.step`.
* ``bare_physics_steps_per_s``: the same model stepped with the PD torque written straight
  into ``joint_f`` (no actuator model).
* ``buffers``: the full physics step with the default MuJoCo Warp buffer capacities
  (``SimConfig.njmax``, ``nconmax``) and with the old ones (``--old-njmax``, ``--old-nconmax``),
  two models side by side, timed in alternating rounds; ``buffers_over_old`` is the ratio of
  their rates.
* ``policy_steps_per_s``: env-steps per second of :meth:`agile_newton.env.MentorEnv.step`
  with random actions (PMTG, 10 physics steps, reward, resets, observations with LiDAR).
* ``lidar_rays_per_s`` and ``lidar_fraction``: LiDAR rays cast per second, and the LiDAR's
  share of the policy step's wall time (one full scan per step plus the masked rescan of the
  envs that auto-reset, timed here as a launch with no env selected).
* ``pybullet_steps_per_s`` / ``mujoco_c_steps_per_s``: one A1 from the same URDF, same PD at
  1 ms, stepped from a Python loop (PyBullet 3, MuJoCo C through Newton's MuJoCo model of one
  world).

Usage::

    python -m benchmarks.throughput --num-envs 1024
    python -m benchmarks.throughput --num-envs 64 --policy-steps 5 --reference-steps 500
    python -m benchmarks.throughput --num-envs 1024 --skip-env --skip-references  # buffers
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from typing import Literal

import numpy as np
import tyro
import warp as wp

from agile_newton import robot


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the throughput benchmark."""

    num_envs: int = 1024
    """Number of batched envs."""
    device: str = "cpu"
    """Warp device, e.g. ``cpu`` or ``cuda:0``."""
    policy_steps: int = 10
    """Timed policy steps (of 10 physics steps each) per measurement."""
    warmup_steps: int = 2
    """Untimed policy steps before each measurement (kernel loading, graph capture)."""
    reference_steps: int = 20000
    """Timed 1 ms steps of the single-robot PyBullet and MuJoCo C references (20 s of robot
    time; with 2,000 the PyBullet figure varied from 18k to 22k steps/s between runs)."""
    contacts: Literal["mujoco", "newton", "both"] = "newton"
    """Contact detection: MuJoCo Warp's own, Newton's CollisionPipeline, or time both."""
    skip_references: bool = False
    """Skip the PyBullet and MuJoCo C references."""
    skip_env: bool = False
    """Skip the environment and LiDAR measurement."""
    old_njmax: int = 128
    """Constraint rows per world of the old buffers the defaults are compared with."""
    old_nconmax: int = 128
    """Contacts per world of the old buffers."""
    buffer_rounds: int = 4
    """Alternating timed rounds (of ``--policy-steps`` each) of the old and the default buffers."""
    skip_buffers: bool = False
    """Skip the comparison of the buffer capacities."""


@wp.kernel
def _pd_into_joint_f(tau: wp.array2d[float], joint_f: wp.array2d[float], offset: int):
    env, m = wp.tid()
    joint_f[env, offset + m] = tau[env, m]


def _time(fn, *, steps: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    wp.synchronize()
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    wp.synchronize()
    return time.perf_counter() - start


def measure_newton(args: Args, *, use_mujoco_contacts: bool) -> dict[str, float]:
    """Time the full and the bare physics step of :class:`A1Sim` [env-steps/s]."""
    from agile_newton.sim import A1Sim, SimConfig

    sim = A1Sim(args.num_envs, device=args.device, config=SimConfig(use_mujoco_contacts=use_mujoco_contacts))
    repeat = sim.config.action_repeat
    full_s = _time(sim.step, steps=args.policy_steps, warmup=args.warmup_steps)

    def bare_policy_step():
        for _ in range(repeat):
            sim.drive.compute_pd(
                sim.joint_q, sim.joint_qd, q_offset=robot.BASE_COORD_COUNT, qd_offset=robot.BASE_DOF_COUNT
            )
            wp.launch(
                _pd_into_joint_f,
                dim=(sim.num_envs, robot.MOTOR_COUNT),
                inputs=[sim.drive.tau_demand, sim.joint_f, robot.BASE_DOF_COUNT],
                device=sim.device,
            )
            sim.newton_step()

    sim.reset_envs(wp.full(sim.num_envs, True, dtype=bool, device=sim.device))
    bare_s = _time(bare_policy_step, steps=args.policy_steps, warmup=args.warmup_steps)
    env_steps = args.num_envs * repeat * args.policy_steps
    return {"physics_steps_per_s": env_steps / full_s, "bare_physics_steps_per_s": env_steps / bare_s}


def measure_buffers(args: Args, *, use_mujoco_contacts: bool) -> dict:
    """Time the full physics step with the default and with the old buffer capacities [env-steps/s].

    Both models are built first and stepped in alternating rounds (the order swapped every
    round), so that a change in the machine's load falls on both.
    """
    from agile_newton.sim import A1Sim, SimConfig

    new = SimConfig(use_mujoco_contacts=use_mujoco_contacts)
    old = dataclasses.replace(new, njmax=args.old_njmax, nconmax=args.old_nconmax)
    sims = {"old": A1Sim(args.num_envs, device=args.device, config=old)}
    sims["new"] = A1Sim(args.num_envs, device=args.device, config=new)
    spent = dict.fromkeys(sims, 0.0)
    for sim in sims.values():
        _time(sim.step, steps=0, warmup=args.warmup_steps)
    for round_ in range(args.buffer_rounds):
        for key in ("old", "new") if round_ % 2 == 0 else ("new", "old"):
            spent[key] += _time(sims[key].step, steps=args.policy_steps, warmup=0)
    env_steps = args.num_envs * new.action_repeat * args.policy_steps * args.buffer_rounds
    rates = {key: env_steps / seconds for key, seconds in spent.items()}
    config = {"old": old, "new": new}
    return {
        "buffers": {
            key: {"njmax": config[key].njmax, "nconmax": config[key].nconmax, "physics_steps_per_s": rate}
            for key, rate in rates.items()
        },
        "buffers_over_old": rates["new"] / rates["old"],
    }


def measure_env(args: Args, *, use_mujoco_contacts: bool) -> dict[str, float]:
    """Time :meth:`MentorEnv.step` with random actions, and the LiDAR scan alone."""
    import torch

    from agile_newton.env import MentorEnv
    from agile_newton.sim import SimConfig

    env = MentorEnv(
        args.num_envs, device=args.device, sim_config=SimConfig(use_mujoco_contacts=use_mujoco_contacts)
    )
    env.reset(seed=0)
    generator = torch.Generator(device=env.device).manual_seed(0)

    def env_step():
        env.step(torch.rand(env.num_envs, env.action_dim, generator=generator, device=env.device) * 2.0 - 1.0)

    step_s = _time(env_step, steps=args.policy_steps, warmup=args.warmup_steps)
    scans = 10 * args.policy_steps
    lidar_s = _time(lambda: env.lidar.compute(env.sim.state.body_q), steps=scans, warmup=1)
    none = wp.zeros(env.num_envs, dtype=bool, device=env.sim.device)
    rescan_s = _time(lambda: env.lidar.compute(env.sim.state.body_q, env_mask=none), steps=scans, warmup=1)
    return {
        "policy_steps_per_s": args.num_envs * args.policy_steps / step_s,
        "lidar_rays_per_s": args.num_envs * env.lidar.ray_count * scans / lidar_s,
        "lidar_fraction": ((lidar_s + rescan_s) / scans) / (step_s / args.policy_steps),
    }


def _pd_torque(q: np.ndarray, qd: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    return kp * (np.asarray(robot.STANDING_POSE) - q) - kd * qd


def measure_pybullet(steps: int) -> float:
    """One A1 on a plane in PyBullet (DIRECT), PD torques from Python, 1 ms steps [steps/s]."""
    from agile_newton.actuator import PDGains
    from benchmarks.pybullet_a1 import PyBulletA1

    kp, kd = PDGains().per_motor()
    with PyBulletA1() as a1:

        def step():
            q, qd = a1.joint_state()
            a1.step(_pd_torque(q, qd, kp, kd))

        return steps / _time(step, steps=steps, warmup=100)


def measure_mujoco_c(steps: int) -> float:
    """One A1 in MuJoCo C (the model Newton hands to MuJoCo), PD torques from Python [steps/s]."""
    import mujoco
    import newton

    from agile_newton.actuator import PDGains

    kp, kd = PDGains().per_motor()
    builder = newton.ModelBuilder()
    robot.add_a1(builder)
    builder.add_shape_box(
        body=-1, xform=wp.transform(wp.vec3(0.0, 0.0, -0.5), wp.quat_identity()), hx=10.0, hy=2.0, hz=0.5
    )
    model = builder.finalize(device="cpu")
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True)
    mj_model = solver.mj_model
    mj_model.opt.timestep = 1e-3
    data = mujoco.MjData(mj_model)
    data.qpos[:] = model.joint_q.numpy()
    motor_q = slice(robot.BASE_COORD_COUNT, robot.BASE_COORD_COUNT + robot.MOTOR_COUNT)
    motor_qd = slice(robot.BASE_DOF_COUNT, robot.BASE_DOF_COUNT + robot.MOTOR_COUNT)

    def step():
        data.qfrc_applied[motor_qd] = _pd_torque(data.qpos[motor_q], data.qvel[motor_qd], kp, kd)
        mujoco.mj_step(mj_model, data)

    return steps / _time(step, steps=steps, warmup=100)


def run(args: Args) -> dict:
    """Run the benchmark and return the result dictionary."""
    if args.num_envs <= 0:
        raise ValueError(f"--num-envs must be positive, got {args.num_envs}")
    result: dict = {
        "device": str(wp.get_device(args.device)),
        "num_envs": args.num_envs,
        "policy_steps": args.policy_steps,
    }
    variants = {"mujoco": [True], "newton": [False], "both": [True, False]}[args.contacts]
    for use_mujoco_contacts in variants:
        measured = measure_newton(args, use_mujoco_contacts=use_mujoco_contacts)
        if len(variants) == 1:
            result["contacts"] = args.contacts
            result.update(measured)
        else:
            key = "mujoco_contacts" if use_mujoco_contacts else "newton_contacts"
            result[key] = measured
    if len(variants) > 1:
        best = max(("mujoco_contacts", "newton_contacts"), key=lambda k: result[k]["physics_steps_per_s"])
        result["contacts"] = best.removesuffix("_contacts")
        result.update(result[best])
    if not args.skip_buffers:
        result.update(measure_buffers(args, use_mujoco_contacts=result["contacts"] == "mujoco"))
    if not args.skip_env:
        result.update(measure_env(args, use_mujoco_contacts=result["contacts"] == "mujoco"))
    result["actuator_over_bare"] = result["physics_steps_per_s"] / result["bare_physics_steps_per_s"]
    if not args.skip_references:
        result["pybullet_steps_per_s"] = measure_pybullet(args.reference_steps)
        result["mujoco_c_steps_per_s"] = measure_mujoco_c(args.reference_steps)
        result["over_pybullet"] = result["physics_steps_per_s"] / result["pybullet_steps_per_s"]
        result["over_mujoco_c"] = result["physics_steps_per_s"] / result["mujoco_c_steps_per_s"]
    return result


def main(argv: list[str] | None = None) -> None:
    wp.config.log_level = wp.LOG_WARNING
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    try:
        result = run(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
