"""A probe: does setting the gait phase when a front toe first touches the hurdle's top help as well?

Usage: ``PYTHONPATH=. python results/hurdle_jump/probe_hurdle_reset.py PROGRAM PHASES``: the
program's evaluation episodes (100 random hurdle positions U(2, 3) m, evaluation seed 0,
unperturbed starts, the LiDAR's edge), run once without and once per phase of ``PHASES`` equally
spaced phases over a cycle, each setting the gait phase to it at the first step a front toe
touches the hurdle's top (the program's own landing reset, if it has one, still acts later).
"""

import math
import sys
from pathlib import Path

import numpy as np
import torch
import warp as wp

from agile_newton.feet import foot_contacts, surface_height
from agile_newton.search.leap_runner import LeapRunner
from agile_newton.search.starts import StartPerturbation
from train import leap_search

UNPERTURBED = StartPerturbation(joint_noise=0.0, push_speed=0.0, yaw_rate=0.0, friction=(0.5, 0.5))
STARTS = 100


def main() -> None:
    """Print the rates without the reset and at each phase."""
    wp.config.quiet = True
    torch.set_num_threads(1)
    count = int(sys.argv[2])
    args = leap_search.Args(
        evaluate=Path(sys.argv[1]),
        course="hurdle",
        gap_size=0.45,
        gap_start_range=(2.0, 3.0),
        lidar_edge=True,
        perturbation=UNPERTURBED,
        evaluation_starts=STARTS,
    )
    episodes = leap_search.prepare_evaluation(args)
    runs = count + 1
    phases = torch.tensor([math.nan] + [2.0 * math.pi * i / count for i in range(count)])
    phases = phases.repeat_interleave(STARTS)
    seen = torch.zeros(runs * STARTS, dtype=torch.bool)

    def reset_at_the_hurdle_touch(env, info, alive, done):
        feet = env.toe_positions()[:, :2]
        shape = dict(
            gap_start=env._gap_start[:, None],
            gap_size=env._gap_size[:, None],
            hurdle_height=env._hurdle_height[:, None],
        )
        touching = foot_contacts(feet, env.toe_radius[:2], **shape)
        on_top = touching & (surface_height(feet[..., 0], **shape) > 0.0)
        first = on_top.any(1) & ~seen & ~done
        reset = first & ~phases.isnan()
        env.pmtg.phase[reset] = phases[reset]
        seen.logical_or_(first | done)

    family = episodes.args.family
    observers = [reset_at_the_hurdle_touch]
    runner = LeapRunner(runs * STARTS, episodes.args, episodes.gait, family, observers=observers)
    programs = np.repeat(episodes.theta[None], runs, axis=0)
    r = runner.run(programs, episodes.layout, np.random.default_rng(0), seed=0, episode=True)
    for i in range(runs):
        label = "none" if i == 0 else f"{phases[i * STARTS]:.2f} rad"
        keys = ("success", "cleared", "fell", "touched_hurdle")
        rates = "  ".join(f"{key} {r[key][i].mean():.0%}" for key in keys)
        print(f"reset at the front toes' hurdle touch, {label}: {rates}", flush=True)


if __name__ == "__main__":
    main()
