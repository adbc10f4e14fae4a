"""A leap program on the hurdle course at several hurdle heights, its trigger moved earlier.

Usage: ``PYTHONPATH=. python results/hurdle_height/probe.py PROGRAM HEIGHTS SHIFTS``, the heights
and the trigger shifts [m] comma separated (``0.05,0.1 0,0.15``): 32 random hurdle positions
U(2, 3) m, unperturbed starts, the near edge seen with the LiDAR, the program's trigger distance
plus each shift (a shift > 0 triggers earlier).
"""

import sys
from pathlib import Path

import numpy as np
import torch
import warp as wp

from agile_newton.search.leap_runner import LeapRunner
from agile_newton.search.starts import StartPerturbation
from train import leap_search

STARTS = 32
UNPERTURBED = StartPerturbation(joint_noise=0.0, push_speed=0.0, yaw_rate=0.0, friction=(0.5, 0.5))


def main() -> None:
    """Print the rates of each height and shift."""
    wp.config.quiet = True
    torch.set_num_threads(1)
    program = Path(sys.argv[1])
    heights = [float(h) for h in sys.argv[2].split(",")]
    shifts = [float(s) for s in sys.argv[3].split(",")]
    for height in heights:
        args = leap_search.Args(
            evaluate=program,
            course="hurdle",
            gap_size=0.45,
            gap_start_range=(2.0, 3.0),
            lidar_edge=True,
            perturbation=UNPERTURBED,
            evaluation_starts=STARTS,
            hurdle_height=height,
        )
        episodes = leap_search.prepare_evaluation(args)
        family = episodes.args.family
        lo, hi = family.trigger_distance
        distance = float(family.decode(episodes.theta)["trigger_distance"])
        programs = np.repeat(episodes.theta[None], len(shifts), axis=0)
        programs[:, 0] = np.clip(2.0 * (distance + np.asarray(shifts) - lo) / (hi - lo) - 1.0, -1.0, 1.0)
        runner = LeapRunner(len(shifts) * STARTS, episodes.args, episodes.gait, family)
        r = runner.run(programs, episodes.layout, np.random.default_rng(0), seed=0, episode=True)
        for i, shift in enumerate(shifts):
            keys = ("cleared", "success", "crossed", "fell", "fell_into_gap")
            rates = "  ".join(f"{key} {r[key][i].mean():.0%}" for key in keys)
            trigger = f"trigger {distance + shift:.2f} m ({shift:+.2f})"
            print(f"hurdle {height:.2f} m, {trigger}: {rates}", flush=True)


if __name__ == "__main__":
    main()
