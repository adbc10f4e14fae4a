"""Figures of analysed episodes: trajectories in the x-z plane, and motor data over time."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from agile_newton.analysis import COT_SPEED_THRESHOLD, positive_mechanical_power
from agile_newton.course import HURDLE_THICKNESS

if TYPE_CHECKING:
    from agile_newton.analysis import EpisodeAnalysis, RobotGeometry
    from agile_newton.episode_record import EpisodeRecord

_LEG_COLORS = {"FR": "tab:red", "FL": "tab:blue", "RR": "tab:orange", "RL": "tab:green"}
_JOINT_STYLES = (":", "--", "-")  # abduction, hip, knee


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
