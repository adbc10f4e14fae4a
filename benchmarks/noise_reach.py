"""How far stage-1 training episodes get under exploration noise alone.

A new PPO policy acts near the zero action (the TG's trot) plus Gaussian noise of its action
std, drawn afresh every policy step. This runs exactly that, the zero action plus noise of each
``--stds`` value in ``--envs-per-std`` envs of the stage-1 course (the gap at 2 m, sizes of the
curriculum's start), for ``--seconds``, and prints per std how many episodes got the trunk to
the gap's near edge within the training episode's 4 s and at all, the median time they took,
and how the episodes ended.

Usage::

    python -m benchmarks.noise_reach
    python -m benchmarks.noise_reach --stds 0 0.05 0.1 --seconds 4
"""

from __future__ import annotations

import collections
import dataclasses

import torch
import tyro
import warp as wp


@dataclasses.dataclass(kw_only=True)
class Args:
    """Options of the noise-reach run."""

    stds: tuple[float, ...] = (0.0, 0.1, 0.25, 0.5)
    """Action noise standard deviations (PPO's initial std is 0.5)."""
    envs_per_std: int = 24
    """Episodes per std."""
    seconds: float = 8.0
    """Episode length [s]; training episodes last 4 s."""
    training_seconds: float = 4.0
    """The training episode's length [s], for the 'within' column."""
    seed: int = 0
    """Seed of the noise and the course draws."""
    device: str = "cpu"
    """Device: cpu or cuda:N."""


@dataclasses.dataclass
class Reach:
    """What the episodes of one std did."""

    std: float
    reached: float
    """Fraction whose trunk got to the near edge."""
    reached_within: float
    """Fraction that got there within ``training_seconds``."""
    median_time: float
    """Median time to the near edge of those that got there [s] (NaN if none)."""
    outcomes: dict[str, int]
    """How the episodes ended: fell into the gap, fell over, success, timeout or non-finite."""


def noise_reach(args: Args) -> list[Reach]:
    """Run the zero action plus noise of every std side by side; one :class:`Reach` per std."""
    from agile_newton.env import MentorEnv
    from agile_newton.task import make_task

    task = dataclasses.replace(make_task("1"), episode_seconds=args.seconds)
    n = args.envs_per_std * len(args.stds)
    env = MentorEnv(n, task=task, device=args.device)
    dev = env.device
    std = torch.tensor(args.stds, device=dev).repeat_interleave(args.envs_per_std)
    gen = torch.Generator(device=dev).manual_seed(args.seed)
    env.reset(seed=args.seed)
    gap_start = wp.to_torch(env.course.gap_start)
    running = torch.ones(n, dtype=torch.bool, device=dev)
    t_edge = torch.full((n,), float("nan"), device=dev)
    kinds = ("timeout", "fell into the gap", "fell over", "success", "non-finite")
    outcome = torch.zeros(n, dtype=torch.long, device=dev)  # index into kinds
    for step in range(env.max_episode_steps):
        noise = torch.randn(n, env.action_dim, generator=gen, device=dev) * std[:, None]
        _, _, terminated, truncated, info = env.step(noise)
        arrived = running & torch.isnan(t_edge) & (info["trunk_x"] >= gap_start)
        t_edge = torch.where(arrived, (step + 1) * env.dt, t_edge)
        done = running & (terminated | truncated)
        ends = (truncated, info["fell_into_gap"], info["fell_over"], info["success"], info["nonfinite"])
        kind = torch.stack(ends, 1)
        outcome = torch.where(done, kind.long().argmax(1), outcome)
        running &= ~done
        if not running.any():
            break
    rows = []
    for i, s in enumerate(args.stds):
        block = slice(i * args.envs_per_std, (i + 1) * args.envs_per_std)
        te = t_edge[block]
        counts = collections.Counter(kinds[k] for k in outcome[block].tolist())
        rows.append(
            Reach(
                std=s,
                reached=float((~torch.isnan(te)).float().mean()),
                reached_within=float((te <= args.training_seconds).float().mean()),
                median_time=float(te.nanmedian()) if (~torch.isnan(te)).any() else float("nan"),
                outcomes=dict(counts),
            )
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv, description=__doc__.split("\n\n")[0])
    wp.config.log_level = wp.LOG_WARNING
    print(f"{'std':>5} {'reached':>8} {f'in {args.training_seconds:g} s':>8} {'median [s]':>10}  outcomes")
    for row in noise_reach(args):
        ends = ", ".join(f"{count} {kind}" for kind, count in sorted(row.outcomes.items()))
        print(f"{row.std:5.2f} {row.reached:8.2f} {row.reached_within:8.2f} {row.median_time:10.2f}  {ends}")


if __name__ == "__main__":
    main()
