"""Open-loop speed of the PMTG trot over a grid of trajectory-generator parameters.

Every grid point ``(f, I, h)`` runs as one env of a batched world on a flat course (the gap is
moved to the end of the track), with zero residuals, for ``--seconds``; the table lists the
mean forward speed until the episode ended (a fall) or the time ran out, fastest first. It
is how the default :class:`~agile_newton.pmtg.PMTGConfig` ranges were centred.

Usage::

    python -m benchmarks.pmtg_sweep
    python -m benchmarks.pmtg_sweep --frequencies 3 3.5 4 --amplitudes 1 --heights -0.1 0
"""

from __future__ import annotations

import dataclasses
import itertools

import torch
import tyro
import warp as wp


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the open-loop sweep."""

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


def _action(value: float, bounds: tuple[float, float]) -> float:
    """The action in [-1, 1] that the affine TG map sends to ``value``."""
    lo, hi = bounds
    return 2.0 * (value - lo) / (hi - lo) - 1.0


def sweep(args: Args) -> list[tuple[float, bool, tuple[float, float, float]]]:
    """``(mean forward speed [m/s], still upright at the end, (f, I, h))`` per grid point, fastest first."""
    from agile_newton.env import MentorEnv
    from agile_newton.pmtg import PMTGConfig
    from agile_newton.task import TaskConfig, UniformCurriculum, fixed

    grid = list(itertools.product(args.frequencies, args.amplitudes, args.heights))
    # ranges wide enough for every grid point; the gap sits at the track end, out of reach
    config = PMTGConfig(
        frequency=(0.0, max(6.0, *args.frequencies)),
        amplitude=(0.0, max(2.0, *args.amplitudes)),
        height=(min(-0.4, *args.heights), max(0.4, *args.heights)),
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


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    rows = sweep(args)
    print(f"{'f [Hz]':>7} {'I':>5} {'h':>6} {'speed [m/s]':>12}  upright")
    for speed, upright, (f, amplitude, h) in rows[: args.top]:
        print(f"{f:7.2f} {amplitude:5.2f} {h:6.2f} {speed:12.3f}  {'yes' if upright else 'no'}")


if __name__ == "__main__":
    main()
