"""Side-by-side fidelity of ``A1Sim`` against PyBullet (the paper's simulator), open loop.

Both simulators get the same joint-target sequences, computed once up front: targets change at
100 Hz (the policy rate) and are held over 10 physics steps of 1 ms. The sequences are

* a grid of PMTG trots ``(f, I, h)`` with zero residuals (:class:`~agile_newton.pmtg.PMTG`),
* standing (the standing pose held), and
* a crouch-and-leap: crouch (hips 0.8 rad, knees -2.5 rad) for 0.6 s, then knees to -0.92 rad
  and hips to 1.6 rad in front, 2.0 rad behind, held.

Actuators: the Newton side is ``A1Sim`` as it is, a 1 kHz PD (:class:`~agile_newton.actuator.PDGains`)
feeding the AK80-6 model (current loop, back-EMF, torque-speed curve, 12 N m peak; the Warp
kernel of :mod:`kernels.actuator`). The PyBullet side runs the same 1 kHz PD in Python and, by
default (``--pybullet-actuator ak80-6``), feeds it through the same AK80-6 model, as the paper's
simulator does: :func:`~agile_newton.actuator.ak80_6_step`, the numpy implementation of the same
equations, 10 substeps of 100 us per 1 ms step, with the winding current of each motor carried
from step to step (zero at the start, as ``A1Sim`` resets it). ``--pybullet-actuator clip``
instead applies the PD torque clipped at 12 N m, with no motor model (what this benchmark did
before). Both start from the standing pose at base height 0.30 m, at rest, and hold the
standing targets for ``--settle-seconds`` before the sequence starts; every distance is
measured from where the trunk was at that moment. All Newton runs are envs of one batched ``A1Sim`` on a flat
ground box; each PyBullet run is one A1 on ``plane.urdf`` (default ``loadURDF`` flags,
default engine parameters, as in Google's motion_imitation code).

For every sequence: trunk x at 1 s and at 2 s, the mean trunk height over the run, the lateral
drift (trunk y at the end) and the highest trunk point. Each run is repeated with the robot
turned by ``--yaw-perturbation`` before it settles (on flat ground a turn should change nothing
but the heading); ``spread`` is how much that changes the 2 s distance along the heading, per
simulator. A spread comparable to the Newton-PyBullet difference says the gait is chaotic there
and the two cannot be expected to agree.

The summary figure is the median over the TG grid of ``|x_newton(2 s) - x_pybullet(2 s)| /
|x_pybullet(2 s)|``. Standing (its distance is about zero) and the leap (one event, not a gait)
are left out of it and reported on their own.

Usage::

    python -m benchmarks.fidelity
    python -m benchmarks.fidelity --mu 1.0 --json fidelity_mu1.json
    python -m benchmarks.fidelity --newton-inertia urdf --pybullet-urdf-inertia
    python -m benchmarks.fidelity --pybullet-actuator clip
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Literal

import numpy as np
import tyro
import warp as wp

from agile_newton import robot
from agile_newton.sim import SimConfig

POLICY_DT = 0.01
"""Target update period [s] (100 Hz)."""
PHYSICS_DT = 1e-3
"""Physics and PD step [s] (1 kHz)."""
TORQUE_LIMIT = 12.0
"""PyBullet torque clip of ``--pybullet-actuator clip`` [N m], the AK80-6 peak."""

PybulletActuator = Literal["ak80-6", "clip"]
"""Actuator of the PyBullet A1: the AK80-6 model fed by the PD, or the PD torque clipped at 12 N m."""

DEFAULT_GRID: tuple[tuple[float, float, float], ...] = (
    (2.0, 0.6, 0.0),
    (2.5, 0.8, 0.0),
    (3.0, 0.5, 0.0),
    (3.0, 1.0, -0.1),
    (3.5, 0.6, 0.0),
    (3.5, 1.0, -0.1),
    (4.0, 1.0, -0.1),
    (4.5, 1.2, -0.1),
    (5.0, 1.4, -0.2),
)


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the fidelity benchmark."""

    grid: tuple[tuple[float, float, float], ...] = DEFAULT_GRID
    """TG settings (frequency [Hz], amplitude I, height h [rad of knee])."""
    seconds: float = 2.0
    """Duration of each sequence [s]."""
    settle_seconds: float = 0.5
    """Standing targets held before each sequence [s]."""
    standing: bool = True
    """Also run the standing sequence."""
    leap: bool = True
    """Also run the crouch-and-leap sequence."""
    yaw_perturbation: float = 0.02
    """Heading change of the repeated runs [rad]; 0 skips them."""
    pybullet_urdf_inertia: bool = False
    """Load the PyBullet A1 with ``URDF_USE_INERTIA_FROM_FILE`` (the link inertias Newton uses).
    Off by default: PyBullet's default, which the paper's code used, recomputes every link's
    inertia from its collision shapes (the trunk's pitch inertia becomes 0.034 kg m^2 instead
    of the URDF's 0.057)."""
    pybullet_actuator: PybulletActuator = "ak80-6"
    """Actuator of the PyBullet A1: ``"ak80-6"``, the PD torque through the AK80-6 model, as the
    Newton side and the paper's simulator have it; ``"clip"``, the PD torque clipped at 12 N m."""
    newton_inertia: robot.InertiaSource | None = None
    """Link inertias of the Newton A1 (``SimConfig.robot_inertia``): ``"pybullet"`` (PyBullet's
    default recomputation) or ``"urdf"``; default: SimConfig's."""
    mu: float | None = None
    """Override the sliding friction of every Newton shape (robot and course); default: SimConfig's."""
    sim: SimConfig = SimConfig()
    """Simulation settings of the Newton side (``--newton-inertia`` and ``--mu`` apply on top)."""
    json: Path | None = None
    """Also write the results to this JSON file."""
    device: str = "cpu"
    """Warp device of the Newton side."""


@dataclasses.dataclass(frozen=True)
class Sequence:
    """One open-loop target sequence."""

    name: str
    kind: str
    """``"tg"``, ``"standing"`` or ``"leap"``."""
    targets: np.ndarray
    """Joint targets, shape ``(steps, 12)`` [rad], one row per policy step."""


def tg_targets(grid: tuple[tuple[float, float, float], ...], steps: int) -> np.ndarray:
    """PMTG joint targets of zero-residual trots, shape ``(len(grid), steps, 12)``."""
    import torch

    from agile_newton.pmtg import PMTG, PMTGConfig

    f, amplitude, h = (np.array(column, dtype=np.float64) for column in zip(*grid, strict=True))
    config = PMTGConfig(
        frequency=(0.0, max(6.0, float(f.max()))),
        amplitude=(0.0, max(2.0, float(amplitude.max()))),
        height=(min(-0.4, float(h.min())), max(0.4, float(h.max()))),
    )

    def to_action(value, bounds):
        return 2.0 * (value - bounds[0]) / (bounds[1] - bounds[0]) - 1.0

    action = torch.zeros(len(grid), 15, dtype=torch.float32)
    action[:, 0] = torch.as_tensor(to_action(f, config.frequency))
    action[:, 1] = torch.as_tensor(to_action(amplitude, config.amplitude))
    action[:, 2] = torch.as_tensor(to_action(h, config.height))
    pmtg = PMTG(len(grid), device=torch.device("cpu"), config=config)
    out = torch.zeros(len(grid), 12)
    targets = np.zeros((len(grid), steps, 12), dtype=np.float32)
    for t in range(steps):
        pmtg.step(action, POLICY_DT, out)
        targets[:, t] = out.numpy()
    return targets


def leap_targets(steps: int, *, crouch_seconds: float = 0.6) -> np.ndarray:
    """Crouch-and-leap targets, shape ``(steps, 12)``: crouch, then extend knees and swing hips back."""
    crouch = np.array([0.0, 0.8, -2.5] * 4, dtype=np.float32)
    leap = np.array([0.0, 1.6, -0.92] * 2 + [0.0, 2.0, -0.92] * 2, dtype=np.float32)
    lower, upper = robot.joint_limits()
    crouch_steps = round(crouch_seconds / POLICY_DT)
    targets = np.where(np.arange(steps)[:, None] < crouch_steps, crouch, leap)
    return np.clip(targets, lower, upper).astype(np.float32)


def make_sequences(args: Args) -> list[Sequence]:
    """The TG grid, then standing and the leap (where enabled)."""
    steps = round(args.seconds / POLICY_DT)
    sequences = [
        Sequence(f"tg f={f:g} I={i:g} h={h:g}", "tg", targets)
        for (f, i, h), targets in zip(args.grid, tg_targets(args.grid, steps), strict=True)
    ]
    if args.standing:
        stand = np.tile(np.asarray(robot.STANDING_POSE, dtype=np.float32), (steps, 1))
        sequences.append(Sequence("standing", "standing", stand))
    if args.leap:
        sequences.append(Sequence("crouch-and-leap", "leap", leap_targets(steps)))
    return sequences


def _yaw_quat_xyzw(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def run_newton(
    targets: np.ndarray,
    yaws: np.ndarray,
    *,
    settle_steps: int,
    mu: float | None,
    device: str,
    inertia: robot.InertiaSource | None = None,
    config: SimConfig | None = None,
) -> np.ndarray:
    """Trunk positions, shape ``(envs, steps + 1, 3)``, of one batched ``A1Sim`` run.

    Row 0 is the position when the sequence starts (after settling); row ``t`` after ``t``
    policy steps.
    """
    from agile_newton.sim import A1Sim

    config = config or SimConfig()
    if mu is not None:
        config = dataclasses.replace(
            config,
            robot_contact=dataclasses.replace(config.robot_contact, mu=mu),
            course_contact=dataclasses.replace(config.course_contact, mu=mu),
        )
    if inertia is not None:
        config = dataclasses.replace(config, robot_inertia=inertia)
    envs, steps, _ = targets.shape
    sim = A1Sim(envs, device=device, config=config)
    initial = sim.initial_q.numpy()
    for env, yaw in enumerate(yaws):
        initial[env, 3:7] = _yaw_quat_xyzw(float(yaw))
    sim.initial_q.assign(initial)
    sim.reset_envs(wp.full(envs, True, dtype=bool, device=sim.device))
    for _ in range(settle_steps):
        sim.step()
    positions = np.zeros((envs, steps + 1, 3))
    positions[:, 0] = sim.joint_q.numpy()[:, :3]
    for t in range(steps):
        sim.drive.target_q.assign(targets[:, t])
        sim.step()
        positions[:, t + 1] = sim.joint_q.numpy()[:, :3]
    return positions


def run_pybullet(
    targets: np.ndarray,
    yaw: float,
    *,
    settle_steps: int,
    urdf_inertia: bool = False,
    actuator: PybulletActuator = "ak80-6",
) -> np.ndarray:
    """Trunk positions, shape ``(steps + 1, 3)``, of one PyBullet A1 run (rows as in :func:`run_newton`).

    Every 1 ms the PD torque from PyBullet's joint positions and velocities goes through the
    AK80-6 model (``actuator="ak80-6"``; the default :class:`~agile_newton.actuator.AK80_6Config`,
    as ``SimConfig`` has it) or is clipped at 12 N m (``"clip"``); PyBullet applies the result.
    """
    import pybullet as p

    from agile_newton.actuator import AK80_6Config, PDGains, ak80_6_step
    from benchmarks.pybullet_a1 import PyBulletA1

    if actuator not in ("ak80-6", "clip"):
        raise ValueError(f"unknown PyBullet actuator {actuator!r}; expected 'ak80-6' or 'clip'")
    kp, kd = (g.astype(np.float64) for g in PDGains().per_motor())
    motor = AK80_6Config()
    current = np.zeros(robot.MOTOR_COUNT)  # winding currents, the actuator state
    repeat = round(POLICY_DT / PHYSICS_DT)
    flags = p.URDF_USE_INERTIA_FROM_FILE if urdf_inertia else 0
    with PyBulletA1(yaw=yaw, flags=flags, physics_dt=PHYSICS_DT) as a1:

        def policy_step(target: np.ndarray) -> None:
            for _ in range(repeat):
                q, qd = a1.joint_state()
                tau = kp * (target - q) - kd * qd
                if actuator == "ak80-6":
                    tau, current[:], _, _ = ak80_6_step(tau, qd, current, motor, PHYSICS_DT)
                else:
                    tau = np.clip(tau, -TORQUE_LIMIT, TORQUE_LIMIT)
                a1.step(tau)

        stand = np.asarray(robot.STANDING_POSE, dtype=np.float64)
        for _ in range(settle_steps):
            policy_step(stand)
        positions = np.zeros((len(targets) + 1, 3))
        positions[0] = a1.base_position()
        for t, target in enumerate(targets):
            policy_step(target.astype(np.float64))
            positions[t + 1] = a1.base_position()
        return positions


def _figures(positions: np.ndarray, yaw: float) -> dict[str, float]:
    """Figures of one run; distances along the initial heading, drift across it."""
    heading = np.array([math.cos(yaw), math.sin(yaw)])
    left = np.array([-heading[1], heading[0]])
    planar = positions[:, :2] - positions[0, :2]
    x = planar @ heading
    one_second = round(1.0 / POLICY_DT)
    return {
        "x_1s": float(x[min(one_second, len(x) - 1)]),
        "x_2s": float(x[-1]),
        "mean_height": float(positions[1:, 2].mean()),
        "lateral_drift": float(planar[-1] @ left),
        "peak_height": float(positions[:, 2].max()),
    }


def _relative(a: float, b: float) -> float:
    return abs(a - b) / abs(b) if b != 0.0 else math.inf


def run(args: Args) -> dict:
    """Run every sequence on both simulators; return the per-sequence figures and the summary."""
    sequences = make_sequences(args)
    settle_steps = round(args.settle_seconds / POLICY_DT)
    targets = np.stack([s.targets for s in sequences])
    yaws = [0.0] + ([args.yaw_perturbation] if args.yaw_perturbation else [])
    newton_positions = run_newton(
        np.concatenate([targets] * len(yaws)),
        np.repeat(yaws, len(sequences)),
        settle_steps=settle_steps,
        mu=args.mu,
        device=args.device,
        inertia=args.newton_inertia,
        config=args.sim,
    ).reshape(len(yaws), len(sequences), -1, 3)
    rows = []
    for i, sequence in enumerate(sequences):
        row = {"name": sequence.name, "kind": sequence.kind}
        for side in ("newton", "pybullet"):
            runs = []
            for k, yaw in enumerate(yaws):
                if side == "newton":
                    positions = newton_positions[k, i]
                else:
                    positions = run_pybullet(
                        sequence.targets,
                        yaw,
                        settle_steps=settle_steps,
                        urdf_inertia=args.pybullet_urdf_inertia,
                        actuator=args.pybullet_actuator,
                    )
                runs.append(_figures(positions, yaw))
            row[side] = runs[0]
            if len(runs) > 1:
                row[side]["x_2s_perturbed"] = runs[1]["x_2s"]
                row[side]["spread"] = _relative(runs[1]["x_2s"], runs[0]["x_2s"])
        row["relative_difference_2s"] = _relative(row["newton"]["x_2s"], row["pybullet"]["x_2s"])
        rows.append(row)
    tg = [r["relative_difference_2s"] for r in rows if r["kind"] == "tg"]
    standing = [r for r in rows if r["kind"] == "standing"]
    config = args.sim
    mu = args.mu if args.mu is not None else max(config.robot_contact.mu, config.course_contact.mu)
    return {
        "newton_foot_ground_mu": mu,
        "pybullet_foot_ground_mu": _pybullet_foot_ground_mu(),
        "newton_inertia": args.newton_inertia or config.robot_inertia,
        "pybullet_urdf_inertia": args.pybullet_urdf_inertia,
        "newton_actuator": "ak80-6",
        "pybullet_actuator": args.pybullet_actuator,
        "seconds": args.seconds,
        "settle_seconds": args.settle_seconds,
        "yaw_perturbation": args.yaw_perturbation,
        "sequences": rows,
        "median_relative_difference_2s": float(np.median(tg)) if tg else None,
        "standing_height": (
            {side: standing[0][side]["mean_height"] for side in ("newton", "pybullet")} if standing else None
        ),
    }


def _pybullet_foot_ground_mu() -> float:
    """Lateral friction of an A1 foot times that of PyBullet's plane (PyBullet's combination rule)."""
    import pybullet as p
    import pybullet_data

    client = p.connect(p.DIRECT)
    try:
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
        plane = p.loadURDF("plane.urdf", physicsClientId=client)
        a1 = p.loadURDF(robot.urdf_path(), physicsClientId=client)
        by_name = {
            p.getJointInfo(a1, j, physicsClientId=client)[12].decode(): j
            for j in range(p.getNumJoints(a1, physicsClientId=client))
        }
        foot = p.getDynamicsInfo(a1, by_name["FR_toe"], physicsClientId=client)[1]
        ground = p.getDynamicsInfo(plane, -1, physicsClientId=client)[1]
        return float(foot * ground)
    finally:
        p.disconnect(client)


_INERTIA_LABELS = {
    "urdf": "from the URDF",
    "pybullet": "recomputed from the collision shapes (PyBullet's default)",
}


_ACTUATOR_LABELS = {
    "ak80-6": "PD into the AK80-6 model",
    "clip": "PD clipped at 12 N m, no motor model",
}


def format_table(result: dict) -> str:
    """The results as a plain-text table."""
    lines = [
        f"actuators: Newton {_ACTUATOR_LABELS[result.get('newton_actuator', 'ak80-6')]} (Warp kernel), "
        f"PyBullet {_ACTUATOR_LABELS[result.get('pybullet_actuator', 'clip')]}"
        + (" (numpy, same equations)" if result.get("pybullet_actuator") == "ak80-6" else ""),
        f"foot-ground friction: Newton {result['newton_foot_ground_mu']:g} (max rule), "
        f"PyBullet {result['pybullet_foot_ground_mu']:g} (product rule)",
        f"link inertias: Newton {_INERTIA_LABELS[result['newton_inertia']]}, PyBullet "
        f"{_INERTIA_LABELS['urdf' if result['pybullet_urdf_inertia'] else 'pybullet']}",
        f"{'sequence':<22} {'x 1 s [m]':>15} {'x 2 s [m]':>15} {'rel. diff':>9} {'height [m]':>15} "
        f"{'drift y [m]':>15} {'peak z [m]':>13} {'spread N / PB':>15}",
        f"{'':<22} {'N / PB':>15} {'N / PB':>15} {'2 s':>9} {'N / PB':>15} {'N / PB':>15} {'N / PB':>13}",
    ]
    for row in result["sequences"]:
        n, b = row["newton"], row["pybullet"]
        spread = ""
        if "spread" in n and row["kind"] != "standing":  # standing: relative to a distance of about 0
            spread = f"{n['spread']:6.0%} / {b['spread']:4.0%}"
        rel = row["relative_difference_2s"]
        lines.append(
            f"{row['name']:<22} {n['x_1s']:6.2f} / {b['x_1s']:6.2f} {n['x_2s']:6.2f} / {b['x_2s']:6.2f} "
            f"{rel if row['kind'] == 'tg' else float('nan'):9.1%} "
            f"{n['mean_height']:6.3f} / {b['mean_height']:6.3f} "
            f"{n['lateral_drift']:6.2f} / {b['lateral_drift']:6.2f} "
            f"{n['peak_height']:5.2f} / {b['peak_height']:5.2f} {spread:>15}"
        )
    median = result["median_relative_difference_2s"]
    if median is not None:
        lines.append(f"median relative difference in 2 s distance over the TG grid: {median:.1%}")
    if result["standing_height"] is not None:
        h = result["standing_height"]
        lines.append(
            f"standing height: Newton {h['newton']:.4f} m, PyBullet {h['pybullet']:.4f} m "
            f"(difference {1000 * abs(h['newton'] - h['pybullet']):.1f} mm)"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    wp.config.quiet = True
    result = run(args)
    print(format_table(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
