"""Open-loop motions of the PMTG action space: the trot's speed, and a leap over the gap.

``trot`` (the default): every grid point ``(f, I, h)`` runs as one env of a batched world on a
flat course (the gap is moved to the end of the track), with zero residuals, for ``--seconds``;
the table lists the mean forward speed until the episode ended (a fall) or the time ran out,
fastest first. It is how the default :class:`~agile_newton.pmtg.PMTGConfig` ranges were centred.

``leap``: the question is whether the policy's own action space (the default ranges) can carry
the A1 over a gap at all, and over which sizes. Each env trots with the zero action from rest
toward the stage-1 gap at 2 m; once its trunk is ``takeoff`` metres before the near edge it
crouches for ``crouch`` seconds (amplitude 0, height at its lower limit, knee residuals at
``-depth`` and hip residuals at ``depth / 2`` times their range, so the feet stay under the
hips), then extends for ``--extend-seconds`` (height and knee residuals at their upper limits,
hip residuals at ``push`` times their range: positive drives the thigh back), then trots on
with the zero action. A deeper crouch than ``depth`` 0.5
puts the trunk under the fall-over height of 0.12 m. The grid is gap size x takeoff x crouch x
depth x push; the table lists, per gap size, how many programs cleared it (the trunk 0.5 m past
the far edge without a fall, as ``cleared_gap_rate`` counts it), fell into it or fell over, the
longest flight, the furthest the trunk got past the far edge (the reach), and the clearing
programs.

Usage::

    python -m benchmarks.pmtg_sweep
    python -m benchmarks.pmtg_sweep --frequencies 3 3.5 4 --amplitudes 1 --heights -0.1 0
    python -m benchmarks.pmtg_sweep --motion leap
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Literal

import numpy as np
import torch
import tyro
import warp as wp

from agile_newton.pmtg import PMTGConfig


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the open-loop sweep."""

    motion: Literal["trot", "leap"] = "trot"
    """``trot``: speed over a grid of TG parameters; ``leap``: a crouch-and-extend program over the gap."""
    frequencies: tuple[float, ...] = (2.0, 3.0, 3.5, 4.0, 4.5, 5.0)
    """Gait frequencies f [Hz]."""
    amplitudes: tuple[float, ...] = (0.6, 0.8, 1.0, 1.2, 1.4, 1.7)
    """Swing amplitudes I [-]."""
    heights: tuple[float, ...] = (-0.2, -0.1, 0.0, 0.1)
    """Walking heights h [rad of knee]."""
    seconds: float = 3.0
    """Duration of each run [s]."""
    top: int = 15
    """Rows of the printed table."""
    device: str = "cpu"
    """Device: cpu or cuda:N."""
    gap_sizes: tuple[float, ...] = (0.3, 0.5, 0.7, 0.9)
    """Leap: gap sizes [m] (the gap starts at 2 m)."""
    takeoffs: tuple[float, ...] = (0.15, 0.3, 0.45, 0.6)
    """Leap: trunk distance before the near edge at which the crouch starts [m]."""
    crouches: tuple[float, ...] = (0.1, 0.2, 0.3)
    """Leap: crouch durations [s]."""
    depths: tuple[float, ...] = (0.0, 0.5)
    """Leap: knee residual of the crouch, as a fraction of the residual range [-]."""
    pushes: tuple[float, ...] = (0.0, 0.5, 1.0)
    """Leap: hip residual during the extension, as a fraction of the residual range [-]."""
    extend_seconds: float = 0.25
    """Leap: duration of the extension [s]."""
    leg_offsets: tuple[float, float, float, float] = PMTGConfig().leg_offsets
    """Phase offsets of FR, FL, RR, RL [cycles]: the default trot, ``0 0 0.5 0.5`` a bound,
    ``0 0 0 0`` a pronk (``PMTGConfig.leg_offsets``)."""


def _action(value: float, bounds: tuple[float, float]) -> float:
    """The action in [-1, 1] that the affine TG map sends to ``value``."""
    lo, hi = bounds
    return 2.0 * (value - lo) / (hi - lo) - 1.0


def sweep(args: Args) -> list[tuple[float, bool, tuple[float, float, float]]]:
    """``(mean forward speed [m/s], still upright at the end, (f, I, h))`` per grid point, fastest first."""
    from agile_newton.env import MentorEnv
    from agile_newton.task import TaskConfig, UniformCurriculum, fixed

    grid = list(itertools.product(args.frequencies, args.amplitudes, args.heights))
    # ranges wide enough for every grid point; the gap sits at the track end, out of reach
    config = PMTGConfig(
        frequency=(0.0, max(6.0, *args.frequencies)),
        amplitude=(0.0, max(2.0, *args.amplitudes)),
        height=(min(-0.4, *args.heights), max(0.4, *args.heights)),
        leg_offsets=args.leg_offsets,
    )
    task = TaskConfig(
        gap_start=UniformCurriculum(low=7.9, high=fixed(7.9)),
        gap_size=UniformCurriculum(low=0.05, high=fixed(0.05)),
        episode_seconds=args.seconds + 1.0,
    )
    env = MentorEnv(len(grid), task=task, device=args.device, pmtg_config=config)
    action = torch.zeros(len(grid), env.action_dim, device=env.device)
    for i, (f, amplitude, h) in enumerate(grid):
        action[i, 0] = _action(f, config.frequency)
        action[i, 1] = _action(amplitude, config.amplitude)
        action[i, 2] = _action(h, config.height)
    env.reset(seed=0)
    alive = torch.ones(len(grid), dtype=torch.bool, device=env.device)
    x_end = torch.zeros(len(grid), device=env.device)
    steps = torch.zeros(len(grid), device=env.device)
    for _ in range(round(args.seconds / env.dt)):
        _, _, terminated, truncated, info = env.step(action)
        x_end = torch.where(alive, info["trunk_x"], x_end)
        steps += alive
        alive &= ~(terminated | truncated)
    speed = (x_end / (steps * env.dt)).cpu().tolist()
    return sorted(zip(speed, alive.cpu().tolist(), grid, strict=True), key=lambda row: -row[0])


LeapProgram = tuple[float, float, float, float, float]
"""``(gap size [m], takeoff [m], crouch [s], depth [-], push [-])``."""
LeapOutcome = tuple[LeapProgram, bool, bool, bool, float, float]
"""``(program, cleared, fell into the gap, fell over, longest flight [s], reach [m])``: the reach
is how far the trunk got past the far edge (negative: short of it)."""


def leap(args: Args) -> list[LeapOutcome]:
    """The outcome of every program of the grid."""
    from agile_newton.env import MentorEnv
    from agile_newton.task import TaskConfig

    config = PMTGConfig(leg_offsets=args.leg_offsets)
    grid: list[LeapProgram] = list(
        itertools.product(args.gap_sizes, args.takeoffs, args.crouches, args.depths, args.pushes)
    )
    env = MentorEnv(len(grid), task=TaskConfig(episode_seconds=6.0), device=args.device, pmtg_config=config)
    dev = env.device
    size, takeoff, crouch, depth, push = (
        torch.tensor(column, device=dev) for column in zip(*grid, strict=True)
    )

    def program(tg: tuple[float, float], hip: torch.Tensor, knee: torch.Tensor) -> torch.Tensor:
        """Actions with amplitude and height ``tg`` (actions in [-1, 1]) and per-env leg residuals."""
        a = torch.zeros(len(grid), env.action_dim, device=dev)
        a[:, 1], a[:, 2] = tg
        residual = a[:, 3:].view(-1, 4, 3)
        residual[:, :, 1] = hip[:, None]
        residual[:, :, 2] = knee[:, None]
        return a

    trot = torch.zeros(len(grid), env.action_dim, device=dev)
    crouched = program((-1.0, -1.0), 0.5 * depth, -depth)
    extended = program((-1.0, 1.0), push, torch.ones_like(push))

    env.reset(seed=0)
    env.course.apply_and_notify(env.sim.solver, 2.0, size.cpu().numpy().astype(np.float32))
    started = torch.full((len(grid),), np.inf, device=dev)  # time the crouch began [s]
    running = torch.ones(len(grid), dtype=torch.bool, device=dev)
    cleared = torch.zeros_like(running)
    fell_in = torch.zeros_like(running)
    fell_over = torch.zeros_like(running)
    flight = torch.zeros(len(grid), device=dev)
    trunk_x = torch.zeros(len(grid), device=dev)
    max_x = torch.zeros(len(grid), device=dev)
    for step in range(env.max_episode_steps):
        t = step * env.dt
        started = torch.where(torch.isinf(started) & (trunk_x >= 2.0 - takeoff), t, started)
        since = t - started  # -inf before the crouch
        action = torch.where(((since >= 0) & (since < crouch))[:, None], crouched, trot)
        extending = (since >= crouch) & (since < crouch + args.extend_seconds)
        action = torch.where(extending[:, None], extended, action)
        _, _, terminated, truncated, info = env.step(action)
        trunk_x = info["trunk_x"]
        max_x = torch.where(running, torch.maximum(max_x, trunk_x), max_x)
        done = running & (terminated | truncated)
        cleared |= done & info["cleared_gap"]
        fell_in |= done & info["fell_into_gap"]
        fell_over |= done & info["fell_over"]
        flight = torch.where(done, info["longest_flight"], flight)
        running &= ~done
        if not running.any():
            break
    reach = max_x - 2.0 - size
    columns = (cleared.tolist(), fell_in.tolist(), fell_over.tolist(), flight.tolist(), reach.tolist())
    return list(zip(grid, *columns, strict=True))


def _print_leap(rows: list[LeapOutcome]) -> None:
    header = ("gap [m]", "programs", "cleared", "fell in", "fell over", "flight [s]", "reach [m]")
    print(" ".join(f"{h:>9}" for h in header))
    for size in sorted({program[0] for program, *_ in rows}):
        group = [row for row in rows if row[0][0] == size]
        counts = [sum(row[k] for row in group) for k in (1, 2, 3)]
        longest = max(row[4] for row in group)
        reach = max(row[5] for row in group)
        print(
            f"{size:9.2f}", " ".join(f"{n:9d}" for n in (len(group), *counts)), f"{longest:9.3f} {reach:9.3f}"
        )
    winners = [row[0] for row in rows if row[1]]
    print("cleared by (gap m, takeoff m, crouch s, depth, push):", " ".join(map(str, winners)) or "-")


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    if args.motion == "leap":
        _print_leap(leap(args))
        return
    rows = sweep(args)
    print(f"{'f [Hz]':>7} {'I':>5} {'h':>6} {'speed [m/s]':>12}  upright")
    for speed, upright, (f, amplitude, h) in rows[: args.top]:
        print(f"{f:7.2f} {amplitude:5.2f} {h:6.2f} {speed:12.3f}  {'yes' if upright else 'no'}")


if __name__ == "__main__":
    main()
