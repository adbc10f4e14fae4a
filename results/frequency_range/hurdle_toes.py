"""Where a program's toes meet the hurdle: on its top, or against its wall, by the episode's outcome.

Runs ``train.leap_search --evaluate``'s episodes (the same options) and records the toe spheres'
centres in every policy step. A toe over the hurdle's wall (its 0.1 m along x, widened by the toe
radius) stands on the top when its centre is within 3 cm under the top plus the radius (and no
higher than 5 mm above that), and is against the wall when lower.

    python results/frequency_range/hurdle_toes.py --evaluate PROGRAM --course hurdle --gap-size 0.45 ...
"""

import sys

import numpy as np
import tyro

from agile_newton.course import HURDLE_THICKNESS
from train import leap_search


def main() -> None:
    """Run the episodes and print the shares."""
    episodes = leap_search.prepare_evaluation(tyro.cli(leap_search.Args))
    args, layout, env = episodes.args, episodes.layout, episodes.runner.env
    feet = []

    def record_toes(env, info, alive, done):
        feet.append(env.toe_positions()[..., [0, 2]].clone().numpy())

    episodes.runner.observers.append(record_toes)
    r = episodes.run()
    toes = np.stack(feet, 1)  # (E, T, 4, 2): x, z
    radius = float(env.toe_radius.max())
    top = float(env.course.hurdle_height.numpy().max()) + radius
    centre = layout[:, 0] + layout[:, 1] / 2
    over = np.abs(toes[..., 0] - centre[:, None, None]) < HURDLE_THICKNESS / 2 + radius
    on_top = (over & (toes[..., 1] < top + 0.005) & (toes[..., 1] > top - 0.03)).any(1)  # (E, 4)
    on_wall = (over & (toes[..., 1] <= top - 0.03)).any(1)
    cleared, fell = r["cleared"][0], r["fell"][0]
    nose_down = fell & (r["fall_pitch"][0] > 0.5)
    groups = {"cleared": cleared, "fell nose down": nose_down, "the others": ~cleared & ~nose_down}
    print(f"{args.evaluate}: {len(layout)} episodes; share of episodes in which each toe (FR FL RR RL) ...")
    for name, chosen in groups.items():
        if chosen.any():
            print(
                f"  {name} ({int(chosen.sum())}): stands on the top {on_top[chosen].mean(0).round(2)}, "
                f"is against the wall {on_wall[chosen].mean(0).round(2)}"
            )


if __name__ == "__main__":
    sys.exit(main())
