"""A probe: does a faster or slower gait after the program turn the timeouts into successes?

Usage: ``PYTHONPATH=. python results/hurdle_jump/probe_runout.py PROGRAM COLUMN VALUES``: the
program's evaluation episodes (100 random hurdle positions U(2, 3) m, evaluation seed 0,
unperturbed starts, the LiDAR's edge), each run once per value of ``VALUES`` (comma separated,
action units) added to knot column ``COLUMN`` (0: the frequency; see
:data:`agile_newton.leap_program.KNOT_LAYOUT`) after the program's last knot, ramped in over the
last knot spacing instead of the return to the base gait.
"""

import sys
from pathlib import Path

import numpy as np
import torch
import warp as wp

from agile_newton.leap_controller import LeapController
from agile_newton.search.leap_runner import LeapRunner
from agile_newton.search.starts import StartPerturbation
from train import leap_search

UNPERTURBED = StartPerturbation(joint_noise=0.0, push_speed=0.0, yaw_rate=0.0, friction=(0.5, 0.5))
STARTS = 100


def main() -> None:
    """Print the rates of each value."""
    wp.config.quiet = True
    torch.set_num_threads(1)
    column, values = int(sys.argv[2]), [float(v) for v in sys.argv[3].split(",")]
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
    offset = torch.zeros(len(values) * STARTS, 8)
    offset[:, column] = torch.tensor(values).repeat_interleave(STARTS)

    class RunOut(LeapController):
        def delta(self) -> torch.Tensor:
            t, spacing = self.program_time(), self.knot_spacing
            ramp = ((t - self.family.knot_count * spacing) / spacing).clamp(0.0, 1.0)[:, None]
            return super().delta() + ramp * offset

    family = episodes.args.family
    runner = LeapRunner(len(values) * STARTS, episodes.args, episodes.gait, family, controller=RunOut)
    programs = np.repeat(episodes.theta[None], len(values), axis=0)
    r = runner.run(programs, episodes.layout, np.random.default_rng(0), seed=0, episode=True)
    for i, value in enumerate(values):
        rates = "  ".join(f"{key} {r[key][i].mean():.0%}" for key in ("success", "cleared", "fell"))
        print(f"column {column} {value:+.2f} after the program: {rates}", flush=True)


if __name__ == "__main__":
    main()
