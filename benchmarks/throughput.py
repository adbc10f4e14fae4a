"""Throughput of the batched A1 simulation, against PyBullet and MuJoCo C on the same machine.

Prints one JSON object on stdout. Every figure is timed in this run:

* ``physics_steps_per_s``: env-steps per second of the full physics step (PD, 10 actuator
  substeps, Newton step), timed through :meth:`agile_newton.sim.A1Sim.step`.
* ``bare_physics_steps_per_s``: the same model stepped with the PD torque written straight
  into ``joint_f`` (no actuator model).
* ``buffers``: the full physics step with the default MuJoCo Warp buffer capacities
  (``SimConfig.njmax``, ``nconmax``) and with the old ones (``--old-njmax``, ``--old-nconmax``),
  two models side by side, stepped in turn, standing and stumbling (``buffer_states``);
  ``buffers_over_old`` is the default's rate over the old's standing (the median of the pairs
  of policy steps, wall time; :func:`measure_buffers`).
* ``policy_steps_per_s``: env-steps per second of :meth:`agile_newton.env.MentorEnv.step`
  with random actions (PMTG, 10 physics steps, reward, resets, observations with LiDAR).
* ``env_over_physics``: the env's step rate over the physics step's (a policy step of the standing
  robots of ``physics_steps_per_s``), both timed in turn in the same rounds (:func:`measure_env`);
  ``_cpu``, the same in this thread's CPU time, which leaves out the time other processes of a
  shared machine hold the core. ``env_physics_steps_per_s`` and ``env_over_own_physics`` time the
  env's own physics step instead, in the states the random actions lead to (the robots stumble
  and fall, which costs the solver more: ``own_physics_over_standing_cpu``, the CPU time of the
  env's physics step over the standing one's): what the env's work beside its physics costs.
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
import time
from typing import Literal

import numpy as np
import warp as wp

from agile_newton import robot
from agile_newton.sim import SimConfig
from benchmarks.cli import run_json_benchmark


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the throughput benchmark."""

    num_envs: int = 1024
    """Number of batched envs."""
    device: str = "cpu"
    """Warp device, e.g. ``cpu`` or ``cuda:0``."""
    policy_steps: int = 10
    """Timed policy steps (of 10 physics steps each) per measurement."""
    warmup_steps: int = 30
    """Untimed policy steps before each measurement: kernel loading, graph capture, and the
    robots' 3 cm drop onto the ground (0.3 s), so that every figure times a standing robot, as
    the MuJoCo C and PyBullet references do (with 2, the old default, the full step was timed
    mostly in free fall, with no contacts)."""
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
    """Timed policy steps of each buffer capacity and state, in units of ``--policy-steps``."""
    buffer_noise: tuple[float, ...] = (0.0, 0.3)
    """States of the buffer comparison: std of the PD targets' offset from the standing pose
    [rad], 0 for standing (see :func:`measure_buffers`)."""
    skip_buffers: bool = False
    """Skip the comparison of the buffer capacities."""
    sim: SimConfig = SimConfig()
    """Simulation settings of every figure (``use_mujoco_contacts`` is set by ``--contacts``);
    the MuJoCo C reference takes its solver options and flags."""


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
    from agile_newton.sim import A1Sim

    config = dataclasses.replace(args.sim, use_mujoco_contacts=use_mujoco_contacts)
    sim = A1Sim(args.num_envs, device=args.device, config=config)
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
    if sim.config.graph:  # replayed as the full step is
        with wp.ScopedCapture(device=sim.device) as capture:
            bare_policy_step()
        graph = capture.graph
        bare_s = _time(lambda: wp.capture_launch(graph), steps=args.policy_steps, warmup=args.warmup_steps)
    else:
        bare_s = _time(bare_policy_step, steps=args.policy_steps, warmup=args.warmup_steps)
    env_steps = args.num_envs * repeat * args.policy_steps
    return {"physics_steps_per_s": env_steps / full_s, "bare_physics_steps_per_s": env_steps / bare_s}


def measure_buffers(args: Args, *, use_mujoco_contacts: bool) -> dict:
    """Time the full physics step with the default and with the old buffer capacities.

    Both models are built first and stepped in turn, one policy step each (the order swapped
    every pair), so that both see the same load of the machine. Each policy step is timed on
    the wall clock and in this thread's CPU time (Warp's CPU kernels run in the calling thread,
    so the CPU time leaves out the time other processes hold the core). Each state of
    ``--buffer-noise`` is timed: 0 holds the standing pose (as the other figures do); a
    positive std adds to every world's standing PD targets a normal offset of that std [rad],
    drawn anew every policy step and the same in both models, so the robots stumble and fall.
    With nothing overflowing, both models move the same to the bit.

    Returns:
        ``buffers``: ``njmax`` and ``nconmax`` of the ``old`` and the ``new`` capacities;
        ``buffer_states``: per noise std, the rates [env-steps/s] of wall time and of CPU time of
        both, ``over_old``, the median over the pairs of the new capacities' rate over the
        old's (wall time), its quartiles and ``over_old_cpu``, the ratio of the CPU-time rates;
        ``buffers_over_old``: the first state's ``over_old``.
    """
    from agile_newton.sim import A1Sim

    new = dataclasses.replace(args.sim, use_mujoco_contacts=use_mujoco_contacts)
    old = dataclasses.replace(new, njmax=args.old_njmax, nconmax=args.old_nconmax)
    config = {"old": old, "new": new}
    env_steps = args.num_envs * new.action_repeat
    states = {}
    for noise in args.buffer_noise:
        sims = {key: A1Sim(args.num_envs, device=args.device, config=c) for key, c in config.items()}
        rng = np.random.default_rng(0)
        standing = np.asarray(robot.STANDING_POSE, np.float32)
        wall = {key: [] for key in sims}
        cpu = {key: [] for key in sims}
        for pair in range(-args.warmup_steps, args.buffer_rounds * args.policy_steps):
            if noise > 0.0:
                offset = rng.normal(0.0, noise, (args.num_envs, robot.MOTOR_COUNT)).astype(np.float32)
                for sim in sims.values():
                    sim.drive.target_q.assign(standing + offset)
            for key in ("old", "new") if pair % 2 == 0 else ("new", "old"):
                wall0, cpu0 = time.perf_counter(), time.thread_time()
                sims[key].step()
                wp.synchronize()
                if pair >= 0:
                    wall[key].append(time.perf_counter() - wall0)
                    cpu[key].append(time.thread_time() - cpu0)
        ratios = np.asarray(wall["old"]) / np.asarray(wall["new"])
        rates = {key: env_steps * len(wall[key]) / sum(wall[key]) for key in sims}
        cpu_rates = {key: env_steps * len(cpu[key]) / sum(cpu[key]) for key in sims}
        states[f"{noise:g}"] = {
            **{f"{key}_physics_steps_per_s": rates[key] for key in sims},
            **{f"{key}_physics_steps_per_cpu_s": cpu_rates[key] for key in sims},
            "over_old": float(np.median(ratios)),
            "over_old_quartiles": [float(q) for q in np.percentile(ratios, [25, 75])],
            "over_old_cpu": cpu_rates["new"] / cpu_rates["old"],
        }
        del sims
    return {
        "buffers": {key: {"njmax": c.njmax, "nconmax": c.nconmax} for key, c in config.items()},
        "buffer_states": states,
        "buffers_over_old": next(iter(states.values()))["over_old"],
    }


def measure_env(args: Args, *, use_mujoco_contacts: bool) -> dict[str, float]:
    """Time :meth:`MentorEnv.step` with random actions against the physics, and the LiDAR scan alone.

    Three steps are timed in turn, ``--policy-steps`` rounds of one each, so that all three see the
    same load of the machine: the env's step, a standing :class:`A1Sim` of the same size on flat
    ground (as ``physics_steps_per_s`` times it) and the env's own physics step
    (:meth:`A1Sim.step` of the env's sim, in the states its random actions lead to, with the
    course). Each on the wall clock and in this thread's CPU time (torch is pinned to one thread
    here; Warp's CPU kernels run in the calling thread).
    """
    import torch

    from agile_newton.env import MentorEnv
    from agile_newton.sim import A1Sim

    torch.set_num_threads(1)
    config = dataclasses.replace(args.sim, use_mujoco_contacts=use_mujoco_contacts)
    env = MentorEnv(args.num_envs, device=args.device, sim_config=config)
    env.reset(seed=0)
    standing = A1Sim(args.num_envs, device=args.device, config=config)
    generator = torch.Generator(device=env.device).manual_seed(0)

    def env_step():
        env.step(torch.rand(env.num_envs, env.action_dim, generator=generator, device=env.device) * 2.0 - 1.0)

    steps = {"env": env_step, "standing": standing.step, "own": env.sim.step}
    for _ in range(args.warmup_steps):
        for step in steps.values():
            step()
    wall = dict.fromkeys(steps, 0.0)
    cpu = dict.fromkeys(steps, 0.0)
    for _ in range(args.policy_steps):
        for key, step in steps.items():
            wp.synchronize()
            wall0, cpu0 = time.perf_counter(), time.thread_time()
            step()
            wp.synchronize()
            wall[key] += time.perf_counter() - wall0
            cpu[key] += time.thread_time() - cpu0
    scans = 10 * args.policy_steps
    lidar_s = _time(lambda: env.lidar.compute(env.sim.state.body_q), steps=scans, warmup=1)
    none = wp.zeros(env.num_envs, dtype=bool, device=env.sim.device)
    rescan_s = _time(lambda: env.lidar.compute(env.sim.state.body_q, env_mask=none), steps=scans, warmup=1)
    env_steps = args.num_envs * args.policy_steps
    return {
        "policy_steps_per_s": env_steps / wall["env"],
        "env_physics_steps_per_s": env_steps * config.action_repeat / wall["own"],
        "env_over_physics": wall["standing"] / wall["env"],
        "env_over_physics_cpu": cpu["standing"] / cpu["env"],
        "env_over_own_physics": wall["own"] / wall["env"],
        "env_over_own_physics_cpu": cpu["own"] / cpu["env"],
        "own_physics_over_standing_cpu": cpu["own"] / cpu["standing"],
        "lidar_rays_per_s": args.num_envs * env.lidar.ray_count * scans / lidar_s,
        "lidar_fraction": ((lidar_s + rescan_s) / scans) / (wall["env"] / args.policy_steps),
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


def measure_mujoco_c(steps: int, *, config: SimConfig | None = None) -> float:
    """One A1 in MuJoCo C (the model Newton hands to MuJoCo), PD torques from Python [steps/s].

    ``config``'s solver options (:meth:`SimConfig.solver_options`) and flags
    (:func:`agile_newton.sim.configure_solver`) set MuJoCo's; the defaults' when ``None``.
    """
    import mujoco
    import newton

    from agile_newton.actuator import PDGains
    from agile_newton.sim import configure_solver

    kp, kd = PDGains().per_motor()
    builder = newton.ModelBuilder()
    robot.add_a1(builder)
    builder.add_shape_box(
        body=-1, xform=wp.transform(wp.vec3(0.0, 0.0, -0.5), wp.quat_identity()), hx=10.0, hy=2.0, hz=0.5
    )
    model = builder.finalize(device="cpu")
    config = config or SimConfig()
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True, **config.solver_options())
    configure_solver(solver, config)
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
        result["mujoco_c_steps_per_s"] = measure_mujoco_c(args.reference_steps, config=args.sim)
        result["over_pybullet"] = result["physics_steps_per_s"] / result["pybullet_steps_per_s"]
        result["over_mujoco_c"] = result["physics_steps_per_s"] / result["mujoco_c_steps_per_s"]
    return result


def main(argv: list[str] | None = None) -> None:
    run_json_benchmark(Args, run, doc=__doc__, argv=argv)


if __name__ == "__main__":
    main()
