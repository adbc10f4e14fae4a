"""The paper's analysis of a trained policy: trajectories, motor data, flight phase, cost of transport.

Example::

    python -m train.analyze --checkpoint runs/gap --out-dir analysis/gap
    python -m train.analyze --checkpoint runs/gap --hurdle runs/hurdle --out-dir analysis/both

Runs one episode per gap start (default 2.15, 2.75 and 3.05 m, as in the paper's figure), plus
one on the hurdle course with ``--hurdle``, and writes to ``--out-dir``:

* ``trajectories.png``: centre of mass and feet in the x-z plane, course drawn;
* ``motors.png``: for the ``--motors-gap-start`` episode, forward speed and CoM height, torque,
  joint speed and mechanical power of the 12 motors, and the cost of transport over time, with
  the flight phases shaded;
* ``summary.json``: the figures the paper quotes (also printed).

Definitions:

* centre of mass: the mass-weighted mean of the body CoMs, from the body poses and
  ``model.body_mass`` / ``model.body_com``;
* foot: the centre of the toe sphere (the collision sphere of each lower-leg body);
* contact: a foot whose sphere is within ``--contact-threshold`` of the course surface below it
  (the ground, the hurdle top; nothing over the gap), the env's rule
  (:func:`agile_newton.feet.foot_contacts`); flight: no foot in contact;
* cost of transport: ``sum_motors max(P_mech, 0) / (m g v)``: the positive part of each motor's
  mechanical output power (torque x joint speed; negative, braking power is not recovered),
  summed, over the robot's weight times its forward speed ``v`` (undefined where ``v <= 0``).
  Motor records are those of the last 1 ms physics step of each 10 ms policy step.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
import tyro

from agile_newton.course import GAP_SIZE, HURDLE_THICKNESS, check_gap
from agile_newton.feet import FOOT_CONTACT_CLEARANCE, foot_contacts
from agile_newton.robot import toe_spheres
from agile_newton.rotation import transform_points
from agile_newton.task import CourseName
from train import checkpoint as ckpt
from train.episode import (
    EpisodeOptions,
    EpisodeRecord,
    PolicyCheckpoint,
    evaluation_task,
    load_checkpoint,
    record_episode,
)
from train.errors import INPUT_ERRORS, exit_on_error

if TYPE_CHECKING:
    from agile_newton.env import MentorEnv

GRAVITY = 9.81
"""Gravitational acceleration [m/s^2]."""
COT_SPEED_THRESHOLD = 1.0
"""The cost of transport range is taken once the forward speed first exceeds this [m/s] (as in the paper)."""
PAPER = {
    "peak_forward_speed": "about 3.2 m/s",
    "mean_motor_torque_range": "0 to 7 N m",
    "max_motor_torque": "below 13 N m",
    "cot_range": "0 to 3 once v > 1 m/s",
    "longest_flight": "about 0.15 s (1.55-1.70 s), power near 0",
    "com_peak_height_over_hurdle": "about 0.6 m",
    "front_feet_peak_height": "0.4 m for the gap at 3.05 m",
}
"""The values the paper's analysis quotes, for comparison."""
_LEG_COLORS = {"FR": "tab:red", "FL": "tab:blue", "RR": "tab:orange", "RL": "tab:green"}
_JOINT_STYLES = (":", "--", "-")  # abduction, hip, knee


# ---------------------------------------------------------------------------------------------- kinematics
def _tensor(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float64))


def world_points(pose: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World positions of points ``local`` (..., 3) given in frames ``pose`` (..., 7: position, xyzw),
    by :func:`agile_newton.rotation.transform_points` (broadcasting)."""
    return transform_points(_tensor(pose), _tensor(local)).numpy()


def robot_com(body_q: np.ndarray, body_mass: np.ndarray, body_com: np.ndarray) -> np.ndarray:
    """Whole-robot centre of mass.

    Args:
        body_q: Body poses ``(T, B, 7)``.
        body_mass: Body masses ``(B,)`` [kg].
        body_com: Body CoMs in the body frames ``(B, 3)`` [m].

    Returns:
        CoM positions ``(T, 3)`` [m].
    """
    com = world_points(body_q, body_com[None])
    return (com * body_mass[None, :, None]).sum(axis=1) / body_mass.sum()


@dataclasses.dataclass(frozen=True)
class RobotGeometry:
    """Mass properties and feet of the robot's bodies (one env's, from the model).

    Attributes:
        body_mass: ``(B,)`` [kg].
        body_com: ``(B, 3)``, in the body frames [m].
        foot_names: Leg of each foot (``FR``, ``FL``, ``RR``, ``RL``).
        foot_body: Body index of each foot ``(F,)``.
        foot_offset: Toe sphere centre in its body's frame ``(F, 3)`` [m].
        foot_radius: Toe sphere radius ``(F,)`` [m].
    """

    body_mass: np.ndarray
    body_com: np.ndarray
    foot_names: tuple[str, ...]
    foot_body: np.ndarray
    foot_offset: np.ndarray
    foot_radius: np.ndarray

    @property
    def mass(self) -> float:
        """Total mass [kg]."""
        return float(self.body_mass.sum())

    @classmethod
    def from_model(cls, model, bodies: int) -> RobotGeometry:
        """Read the first ``bodies`` bodies of a Newton model; feet are their sphere shapes.

        Raises:
            ValueError: A body has more than one sphere shape, or none has any.
        """
        feet_bodies, offsets, radii = toe_spheres(model, bodies)
        labels = [model.body_label[b].rsplit("/", 1)[-1] for b in feet_bodies]
        return cls(
            body_mass=model.body_mass.numpy()[:bodies].astype(np.float64),
            body_com=model.body_com.numpy()[:bodies].astype(np.float64),
            foot_names=tuple(label.split("_", 1)[0] for label in labels),
            foot_body=feet_bodies,
            foot_offset=offsets.astype(np.float64),
            foot_radius=radii.astype(np.float64),
        )

    def feet(self, body_q: np.ndarray) -> np.ndarray:
        """Foot (toe sphere centre) positions ``(T, F, 3)`` from body poses ``(T, B, 7)``."""
        return world_points(body_q[:, self.foot_body], self.foot_offset[None])


# ---------------------------------------------------------------------------------------------- contact
def flight_phases(flight: np.ndarray, time: np.ndarray, dt: float) -> list[tuple[float, float]]:
    """Intervals of consecutive flight samples.

    Args:
        flight: ``(T,)`` bool, true where no foot is in contact.
        time: Sample times ``(T,)`` [s], ``dt`` apart.
        dt: Sample spacing [s].

    Returns:
        ``(start, end)`` per phase [s]: the first flight sample's time and the time of the first
        contact sample after it (``last flight sample + dt``), so ``end - start`` is the number
        of flight samples times ``dt``.
    """
    f = np.concatenate(([False], np.asarray(flight, dtype=bool), [False])).astype(np.int8)
    starts = np.flatnonzero(np.diff(f) == 1)
    ends = np.flatnonzero(np.diff(f) == -1)
    return [(float(time[s]), float(time[e - 1] + dt)) for s, e in zip(starts, ends, strict=True)]


# ---------------------------------------------------------------------------------------------- energy
def positive_mechanical_power(power: np.ndarray) -> np.ndarray:
    """Sum over motors of the positive part of each motor's power: ``(T, M) -> (T,)`` [W]."""
    return np.clip(power, 0.0, None).sum(axis=-1)


def cost_of_transport(
    power: np.ndarray, speed: np.ndarray, mass: float, *, gravity: float = GRAVITY
) -> np.ndarray:
    """Cost of transport ``sum_m max(P_m, 0) / (m g v)`` per sample (NaN where ``v <= 0``).

    Args:
        power: Mechanical output power per motor ``(T, M)`` [W].
        speed: Forward speed ``(T,)`` [m/s].
        mass: Robot mass [kg].
        gravity: Gravitational acceleration [m/s^2].

    Returns:
        ``(T,)``, dimensionless (J / (N m)).
    """
    speed = np.asarray(speed, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = positive_mechanical_power(power) / (mass * gravity * speed)
    return np.where(speed > 0.0, cot, np.nan)


def range_once_faster(values: np.ndarray, speed: np.ndarray, threshold: float) -> tuple[float, float] | None:
    """``(min, max)`` of the finite ``values`` from the first sample with ``speed > threshold`` on.

    Returns ``None`` if the speed never exceeds the threshold or no value after it is finite.
    """
    above = np.flatnonzero(np.asarray(speed) > threshold)
    if above.size == 0:
        return None
    rest = np.asarray(values)[above[0] :]
    rest = rest[np.isfinite(rest)]
    return (float(rest.min()), float(rest.max())) if rest.size else None


# ---------------------------------------------------------------------------------------------- one episode
@dataclasses.dataclass(frozen=True)
class EpisodeAnalysis:
    """Derived quantities of one recorded episode (times as in :class:`~train.episode.EpisodeRecord`).

    Attributes:
        record: The episode.
        com: Robot CoM at the pose times ``(L, 3)`` [m].
        feet: Foot positions at the pose times ``(L, F, 3)`` [m].
        contacts: Foot contacts at the pose times ``(L, F)``.
        flight: No foot in contact, ``(L,)``.
        phases: Flight phases ``(start, end)`` [s] after the first touchdown.
        cot: Cost of transport at the step times ``(L,)``.
    """

    record: EpisodeRecord
    com: np.ndarray
    feet: np.ndarray
    contacts: np.ndarray
    flight: np.ndarray
    phases: list[tuple[float, float]]
    cot: np.ndarray


def analyze_episode(
    record: EpisodeRecord, robot: RobotGeometry, *, contact_threshold: float
) -> EpisodeAnalysis:
    """Compute CoM, feet, contacts, flight phases and cost of transport of an episode."""
    feet = robot.feet(record.body_q)
    contacts = foot_contacts(
        _tensor(feet),
        _tensor(robot.foot_radius),
        gap_start=record.gap_start,
        gap_size=record.gap_size,
        hurdle_height=record.hurdle_height,
        clearance=contact_threshold,
    ).numpy()
    flight = ~contacts.any(axis=1)
    # the robot starts in the air above its standing height: that drop is no flight phase of the gait
    phases = [p for p in flight_phases(flight, record.pose_time, record.dt) if p[0] > 0.0]
    return EpisodeAnalysis(
        record=record,
        com=robot_com(record.body_q, robot.body_mass, robot.body_com),
        feet=feet,
        contacts=contacts,
        flight=flight,
        phases=phases,
        cot=cost_of_transport(record.mechanical_power, record.forward_velocity, robot.mass),
    )


def _span(values) -> list[float] | None:
    return None if values is None else [float(v) for v in values]


def episode_summary(a: EpisodeAnalysis, robot: RobotGeometry) -> dict:
    """The paper's figures of one episode.

    Returns:
        ``course``, ``gap_start``, ``gap_size``, ``hurdle_height``, ``outcome``,
        ``episode_return``, ``duration`` [s]; ``peak_forward_speed`` [m/s];
        ``com_peak_height`` and ``com_peak_height_over_gap`` (while the CoM is above the gap;
        over the hurdle on the hurdle course; ``None`` if it never gets there) [m];
        ``front_feet_peak_height`` [m]; ``mean_motor_torque_range`` (min and max over time of the
        mean of ``|tau|`` over the 12 motors) and ``max_motor_torque`` [N m]; ``max_joint_speed``
        [rad/s]; ``peak_positive_power`` [W]; ``cot_range`` once the speed exceeds
        :data:`COT_SPEED_THRESHOLD`; ``flight_phases`` and ``longest_flight`` (``start``, ``end``,
        ``duration`` [s] and ``mean_positive_power`` [W] during it, ``None`` without flight).
    """
    r = a.record
    over_gap = (a.com[:, 0] >= r.gap_start) & (a.com[:, 0] <= r.gap_start + r.gap_size)
    front = [i for i, name in enumerate(robot.foot_names) if name.startswith("F")]
    abs_torque = np.abs(r.motor_torque)
    mean_torque = abs_torque.mean(axis=1)
    power = positive_mechanical_power(r.mechanical_power)
    longest = None
    if a.phases:
        start, end = max(a.phases, key=lambda p: p[1] - p[0])
        during = (r.step_time > start) & (r.step_time <= end)
        longest = {
            "start": start,
            "end": end,
            "duration": end - start,
            "mean_positive_power": float(power[during].mean()),
        }
    return {
        "course": r.course,
        "gap_start": r.gap_start,
        "gap_size": r.gap_size,
        "hurdle_height": r.hurdle_height,
        "outcome": r.outcome,
        "episode_return": r.episode_return,
        "duration": r.length * r.dt,
        "peak_forward_speed": float(r.forward_velocity.max()),
        "com_peak_height": float(a.com[:, 2].max()),
        "com_peak_height_over_gap": float(a.com[over_gap, 2].max()) if over_gap.any() else None,
        "front_feet_peak_height": float(a.feet[:, front, 2].max()),
        "mean_motor_torque_range": [float(mean_torque.min()), float(mean_torque.max())],
        "max_motor_torque": float(abs_torque.max()),
        "max_joint_speed": float(np.abs(r.motor_speed).max()),
        "peak_positive_power": float(power.max()),
        "cot_range": _span(range_once_faster(a.cot, r.forward_velocity, COT_SPEED_THRESHOLD)),
        "flight_phases": [list(p) for p in a.phases],
        "longest_flight": longest,
    }


# ---------------------------------------------------------------------------------------------- figures
def _label(r: EpisodeRecord) -> str:
    hurdle = f", {r.hurdle_height:g} m hurdle" if r.hurdle_height > 0 else ""
    return f"{r.course} course, {r.gap_size:g} m gap at {r.gap_start:g} m{hurdle} ({r.outcome})"


def _draw_course(ax, r: EpisodeRecord) -> None:
    from matplotlib.patches import Rectangle

    depth = 0.15
    end = r.gap_start + r.gap_size
    ax.add_patch(Rectangle((-1.0, -depth), r.gap_start + 1.0, depth, color="0.75", lw=0))
    ax.add_patch(Rectangle((end, -depth), 8.0 - end, depth, color="0.75", lw=0))
    if r.hurdle_height > 0:
        centre = r.gap_start + 0.5 * r.gap_size
        ax.add_patch(
            Rectangle(
                (centre - 0.5 * HURDLE_THICKNESS, -depth),
                HURDLE_THICKNESS,
                r.hurdle_height + depth,
                color="tab:brown",
                lw=0,
            )
        )


def plot_trajectories(analyses: list[EpisodeAnalysis], robot: RobotGeometry, path: Path) -> None:
    """CoM and feet in the x-z plane, one row per episode, with the course drawn."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 1.9 * len(analyses) + 0.4))
    axes = fig.subplots(len(analyses), 1, squeeze=False)
    for ax, a in zip(axes[:, 0], analyses, strict=True):
        r = a.record
        _draw_course(ax, r)
        for i, name in enumerate(robot.foot_names):
            ax.plot(
                a.feet[:, i, 0], a.feet[:, i, 2], lw=0.8, color=_LEG_COLORS.get(name), label=f"{name} foot"
            )
        ax.plot(a.com[:, 0], a.com[:, 2], lw=2.0, color="k", label="CoM")
        if r.use_mentor:
            target = r.mentor_target
            ax.plot(target[0], target[2], "x", color="tab:green", ms=8, label="mentor target")
        ax.set_xlim(-0.3, 6.5)
        ax.set_ylim(-0.15, 0.75)
        ax.set_aspect("equal")
        ax.set_ylabel("z [m]")
        ax.set_title(_label(r), fontsize=9, loc="left")
    axes[-1, 0].set_xlabel("x [m]")
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_motors(a: EpisodeAnalysis, robot: RobotGeometry, path: Path) -> None:
    """Speed, CoM height, motor torque, joint speed, power and cost of transport over time."""
    from matplotlib.figure import Figure

    from agile_newton.robot import JOINT_NAMES

    r = a.record
    t = r.step_time
    fig = Figure(figsize=(10, 12))
    axes = fig.subplots(5, 1, sharex=True)
    ax = axes[0]
    ax.plot(t, r.forward_velocity, color="k", label="forward speed [m/s]")
    ax.plot(r.pose_time, a.com[:, 2], color="tab:purple", label="CoM height [m]")
    ax.set_ylabel("speed, height")
    ax.legend(fontsize=7, loc="upper left")
    panels = (
        (axes[1], r.motor_torque, "torque [N m]"),
        (axes[2], r.motor_speed, "joint speed [rad/s]"),
        (axes[3], r.mechanical_power, "mech. power [W]"),
    )
    for ax, values, ylabel in panels:
        for m, name in enumerate(JOINT_NAMES):
            ax.plot(
                t,
                values[:, m],
                lw=0.6,
                ls=_JOINT_STYLES[m % 3],
                color=_LEG_COLORS[name[:2]],
                label=name.removesuffix("_joint") if ax is axes[1] else None,
            )
        ax.set_ylabel(ylabel)
    axes[1].plot(t, np.abs(r.motor_torque).mean(axis=1), lw=2.0, color="k", label="mean |torque|")
    axes[1].legend(fontsize=6, ncol=7, loc="upper left")
    axes[3].plot(t, positive_mechanical_power(r.mechanical_power), lw=1.5, color="k", label="total positive")
    axes[3].legend(fontsize=7, loc="upper left")
    ax = axes[4]
    ax.plot(t, a.cot, color="k")
    above = np.flatnonzero(r.forward_velocity > COT_SPEED_THRESHOLD)
    if above.size:
        ax.axvline(t[above[0]], color="tab:red", ls="--", lw=0.8, label=f"v > {COT_SPEED_THRESHOLD:g} m/s")
        ax.legend(fontsize=7, loc="upper right")
    finite = a.cot[np.isfinite(a.cot)]
    ax.set_ylim(0.0, max(1.0, min(10.0, float(np.percentile(finite, 95)) * 1.5)) if finite.size else 10.0)
    ax.set_ylabel("cost of transport")
    ax.set_xlabel("time [s]")
    for ax in axes:
        for start, end in a.phases:
            ax.axvspan(start, end, color="tab:cyan", alpha=0.25, lw=0)
    axes[0].set_title(_label(r) + "; flight phases shaded", fontsize=9, loc="left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


# ---------------------------------------------------------------------------------------------- CLI
@dataclasses.dataclass(kw_only=True)
class AnalyzeArgs(EpisodeOptions):
    """Options of an analysis."""

    out_dir: Path = Path("analysis")
    """Directory for the figures and summary.json."""
    gap_starts: tuple[float, ...] = (2.15, 2.75, 3.05)
    """Gap starts of the trajectory episodes [m]."""
    motors_gap_start: float = 2.75
    """Gap start of the episode whose motor data and cost of transport are plotted [m]."""
    hurdle: Path | None = None
    """Checkpoint or run directory of a hurdle-course policy: adds its episode over the hurdle."""
    hurdle_gap_start: float = 2.5
    """Gap start of the hurdle episode [m]."""
    contact_threshold: float = FOOT_CONTACT_CLEARANCE
    """Largest gap between toe sphere and course surface that counts as contact [m] (the env's)."""


def _episode(
    policy: PolicyCheckpoint, course: CourseName, gap_start: float, args: AnalyzeArgs
) -> tuple[EpisodeRecord, MentorEnv]:
    task = evaluation_task(
        args.stage or policy.stage,
        course,
        gap_start=gap_start,
        gap_size=GAP_SIZE[course],
        episode_seconds=args.episode_seconds,
    )
    return record_episode(
        policy, task, device=args.device, seed=args.seed, desc=f"{course} episode, gap at {gap_start:g} m"
    )


def analyze(args: AnalyzeArgs) -> dict:
    """Run the episodes, write the figures and ``summary.json``; return the summary.

    Raises:
        ValueError: Bad options.
        CheckpointError: Missing or unreadable checkpoint.
    """
    if not args.gap_starts:
        raise ValueError("--gap-starts needs at least one value")
    if not args.contact_threshold >= 0.0:
        raise ValueError(f"--contact-threshold must be non-negative, got {args.contact_threshold}")
    policy = load_checkpoint(args.checkpoint, stage=args.stage, member=args.member)
    course = args.course or policy.course
    starts = list(args.gap_starts)
    if not any(abs(g - args.motors_gap_start) < 1e-9 for g in starts):
        starts.append(args.motors_gap_start)
    for g in starts:
        check_gap(g, GAP_SIZE[course])
    hurdle_policy = None
    if args.hurdle is not None:
        hurdle_policy = load_checkpoint(args.hurdle, stage=args.stage)
        check_gap(args.hurdle_gap_start, GAP_SIZE["hurdle"])
    args.out_dir.mkdir(parents=True, exist_ok=True)

    # (policy, course, gap start, shown in the trajectory figure)
    runs = [(policy, course, g, i < len(args.gap_starts)) for i, g in enumerate(starts)]
    if hurdle_policy is not None:
        runs.append((hurdle_policy, "hurdle", args.hurdle_gap_start, True))
    robot = None
    analyses: list[EpisodeAnalysis] = []
    for p, c, g, _ in runs:
        record, env = _episode(p, c, g, args)
        if robot is None:
            robot = RobotGeometry.from_model(env.sim.model, env.sim.bodies_per_env)
        analyses.append(analyze_episode(record, robot, contact_threshold=args.contact_threshold))

    motors = analyses[next(i for i, g in enumerate(starts) if abs(g - args.motors_gap_start) < 1e-9)]
    trajectories = [a for a, run in zip(analyses, runs, strict=True) if run[3]]
    plot_trajectories(trajectories, robot, args.out_dir / "trajectories.png")
    plot_motors(motors, robot, args.out_dir / "motors.png")
    summary = {
        "checkpoint": str(policy.path),
        "hurdle_checkpoint": None if hurdle_policy is None else str(hurdle_policy.path),
        "stage": args.stage or policy.stage,
        "contact_threshold": args.contact_threshold,
        "cot_speed_threshold": COT_SPEED_THRESHOLD,
        "robot_mass": robot.mass,
        "motors": episode_summary(motors, robot),
        "episodes": [episode_summary(a, robot) for a in trajectories],
        "paper": PAPER,
    }
    ckpt.save_json(summary, args.out_dir / "summary.json")
    return summary


def _fmt(value, unit: str = "", digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        return f"{value[0]:.{digits}f} to {value[1]:.{digits}f}{unit}"
    return f"{value:.{digits}f}{unit}"


def format_summary(summary: dict) -> str:
    """The summary as printable tables: the motor episode against the paper, then every episode."""
    m = summary["motors"]
    flight = m["longest_flight"]
    hurdles = [e for e in summary["episodes"] if e["hurdle_height"] > 0]
    rows = [
        ("peak forward speed", _fmt(m["peak_forward_speed"], " m/s"), PAPER["peak_forward_speed"]),
        ("mean motor torque", _fmt(m["mean_motor_torque_range"], " N m"), PAPER["mean_motor_torque_range"]),
        ("max motor torque", _fmt(m["max_motor_torque"], " N m"), PAPER["max_motor_torque"]),
        ("cost of transport", _fmt(m["cot_range"]), PAPER["cot_range"]),
        (
            "longest flight",
            "-"
            if flight is None
            else f"{flight['duration']:.2f} s ({flight['start']:.2f}-{flight['end']:.2f} s), "
            f"{flight['mean_positive_power']:.0f} W",
            PAPER["longest_flight"],
        ),
        (
            "CoM peak over hurdle",
            _fmt(hurdles[0]["com_peak_height_over_gap"] if hurdles else None, " m"),
            PAPER["com_peak_height_over_hurdle"],
        ),
    ]
    lines = [
        f"motor episode: {m['course']} course, gap at {m['gap_start']:g} m, {m['outcome']}, "
        f"{m['duration']:.2f} s"
    ]
    width = max(len(r[0]) for r in rows)
    vwidth = max(len(r[1]) for r in rows)
    lines += [f"  {'':<{width}}  {'this policy':<{vwidth}}  paper"]
    lines += [f"  {name:<{width}}  {value:<{vwidth}}  {paper}" for name, value, paper in rows]
    lines.append(
        "episodes:  course  gap start  outcome        peak v   CoM peak over gap  front feet peak  flight"
    )
    for e in summary["episodes"]:
        f = e["longest_flight"]
        lines.append(
            f"           {e['course']:<6}  {e['gap_start']:>7.2f} m  {e['outcome']:<13}  "
            f"{e['peak_forward_speed']:4.2f} m/s  {_fmt(e['com_peak_height_over_gap'], ' m'):>17}  "
            f"{e['front_feet_peak_height']:13.2f} m  "
            f"{'-' if f is None else format(f['duration'], '.2f') + ' s'}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    import warp as wp

    args = tyro.cli(AnalyzeArgs, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    with exit_on_error(catch=INPUT_ERRORS):
        summary = analyze(args)
    print(format_summary(summary))
    written = (args.out_dir / name for name in ("trajectories.png", "motors.png", "summary.json"))
    print("wrote " + ", ".join(str(path) for path in written))


if __name__ == "__main__":
    main()
