"""A probe: does a trigger distance that grows with the run-up's speed time the takeoff better?

Usage: ``PYTHONPATH=. python results/hurdle_jump/probe_trigger_speed.py PROGRAM GAINS``: the
program's evaluation episodes (100 random hurdle positions U(2, 3) m, evaluation seed 0,
unperturbed starts, the LiDAR's edge), run once per gain ``k`` of the comma-separated ``GAINS``
[s], each with the trigger distance ``d + k (v - 1.88 m/s)`` until the trigger, ``v`` the phase
sync's smoothed forward speed and 1.88 m/s the program's mean edge speed (``k = 0``: the program).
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
REFERENCE_SPEED = 1.88
"""The program's mean edge speed over its evaluation positions [m/s] (``eval_reset.json``)."""


def main() -> None:
    """Print the rates at each gain."""
    wp.config.quiet = True
    torch.set_num_threads(1)
    gains = [float(g) for g in sys.argv[2].split(",")]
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
    per_env = torch.tensor(gains).repeat_interleave(STARTS)

    class SpeedScaled(LeapController):
        """The program with its trigger distance moved by the run-up's speed until the trigger."""

        def observe(self, trunk_x, gap_start, **kwargs):
            if not hasattr(self, "_distance"):
                self._distance = self.trigger_distance.clone()
            waiting = self.trigger_step < 0
            scaled = self._distance + per_env * (self._speed - REFERENCE_SPEED)
            self.trigger_distance = torch.where(waiting, scaled, self.trigger_distance)
            super().observe(trunk_x, gap_start, **kwargs)

    family = episodes.args.family
    runner = LeapRunner(len(gains) * STARTS, episodes.args, episodes.gait, family, controller=SpeedScaled)
    programs = np.repeat(episodes.theta[None], len(gains), axis=0)
    r = runner.run(programs, episodes.layout, np.random.default_rng(0), seed=0, episode=True)
    for i, gain in enumerate(gains):
        keys = ("success", "cleared", "fell", "touched_hurdle")
        rates = "  ".join(f"{key} {r[key][i].mean():.0%}" for key in keys)
        print(f"trigger distance gain {gain:+.2f} s: {rates}", flush=True)


if __name__ == "__main__":
    main()
